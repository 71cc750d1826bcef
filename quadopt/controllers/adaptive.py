"""``se3-adaptive``: the report's controller with an online estimate of the vehicle's mass.

The report blames its 0.10-0.15 m altitude offset on a wrong mass estimate, and the SE(3)
law has no integral action: a vehicle ``m_true / m_model`` times heavier than the model hovers
``g (m_true / m_model - 1) / Kp_z`` low. ``se3-adaptive`` flies eqs. 1-5 with an estimated mass
``m_hat`` in place of the model's (``F_des = m_hat (r_des'' + g e3)``) and adapts it from the
vertical tracking error (model-reference adaptive control, Slotine and Li 1991, ch. 8)::

    s          = (z' - z_T') + lambda (z - z_T)
    m_hat'     = -(K m_hat / g) s (r_des,z'' + g) / g

With ``m_hat`` equal to the effective mass (the true mass over the thrust scale) the vehicle
tracks as the ideal PD loop does. Linearised about hover, the vertical loop with adaptation is
``p^3 + Kd p^2 + (Kp + K) p + K lambda`` (a PD loop with an added, filtered integral action;
with the defaults lambda = 3 1/s and K = 10 1/s^2 its slowest pole is at -3 rad/s, 0.34 s). Why
an estimate rather than a plain integrator: the mass also scales the feed-forward of the
reference acceleration, so a correct ``m_hat`` removes the offset and the lag of every
manoeuvre, where an integrator removes only the steady offset.

Anti-windup: the estimate does not grow while the commanded thrust is at the vehicle's
``thrust_fraction`` limit (nor shrink at zero thrust), and it is projected onto
``[mass_min_ratio, mass_max_ratio]`` times the model's mass (a bounded estimate). The estimate
is logged at every tick as ``mass_estimate_kg``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numba
import numpy as np

from quadopt.control import (
    CMD_SIZE,
    CONTROLLER_SIGNATURE,
    M_G,
    M_MASS,
    Command,
    CommandMode,
    CompiledController,
    ControlSetup,
)
from quadopt.controllers.se3 import P_KD, P_KP, SE3_PARAMS, SE3_PARAMS_SIZE, geometric_command, pack_se3
from quadopt.dynamics import FlightState
from quadopt.plugin import ParamSpec, PluginSpec

__all__ = ["SE3Adaptive"]

# Packed parameter indices after se3's.
_A = SE3_PARAMS_SIZE
P_K, P_LAMBDA, P_MMIN, P_MMAX, P_DT, P_TMAX = _A, _A + 1, _A + 2, _A + 3, _A + 4, _A + 5


@numba.njit(CONTROLLER_SIGNATURE, cache=True, nogil=True, error_model="numpy")
def adaptive_step(t, meas, ref, model, params, state, out):  # pragma: no cover - compiled
    """The compiled path of ``se3-adaptive``; ``state[0]`` is the mass estimate, kg."""
    m_hat = state[0]
    geometric_command(meas, ref, model, params, m_hat, out)
    g = model[M_G]
    ez = meas[2] - ref[2]
    evz = meas[5] - ref[5]
    a_des_z = ref[8] - params[P_KD + 2] * evz - params[P_KP + 2] * ez
    s = evz + params[P_LAMBDA] * ez
    dm = -(params[P_K] * m_hat / g) * s * (a_des_z + g) / g * params[P_DT]
    if (dm > 0.0 and out[0] >= params[P_TMAX]) or (dm < 0.0 and out[0] <= 0.0):
        dm = 0.0  # anti-windup: the thrust is at a limit, more estimate would not act
    m_hat += dm
    m_hat = min(max(m_hat, params[P_MMIN] * model[M_MASS]), params[P_MMAX] * model[M_MASS])
    state[0] = m_hat


class SE3Adaptive:
    """se3 with an adaptive mass estimate (removes the altitude offset of a mis-estimated mass).

    Args:
        **params: se3's (``kp_xy``, ``kp_z``, ``damping``, ``feedforward``) and
            ``adaptation_gain`` K (1/s^2), ``adaptation_zero`` lambda (1/s),
            ``mass_min_ratio``, ``mass_max_ratio``, ``initial_mass_ratio`` (of the model's mass).
    """

    spec: ClassVar[PluginSpec] = PluginSpec(
        name="se3-adaptive",
        description="se3 with an online mass estimate (MRAC on the vertical error, anti-windup, bounded)",
        params=SE3_PARAMS + (
            ParamSpec("adaptation_gain", 10.0, low=0.0, high=1e3,
                      description="K, 1/s^2: the stiffness the adaptation adds to the vertical loop (0: se3)"),
            ParamSpec("adaptation_zero", 3.0, low=0.0, high=100.0,
                      description="lambda, 1/s: weight of the position error in s = e' + lambda e"),
            ParamSpec("mass_min_ratio", 0.5, low=0.01, high=1.0,
                      description="smallest mass estimate, fraction of the model's mass"),
            ParamSpec("mass_max_ratio", 2.0, low=1.0, high=100.0,
                      description="largest mass estimate, fraction of the model's mass"),
            ParamSpec("initial_mass_ratio", 1.0, low=0.01, high=100.0,
                      description="the estimate at the start, fraction of the model's mass"),
        ),
        capabilities=frozenset({"compiled", "adaptive"}),
    )
    log_names: tuple[str, ...] = ("mass_estimate_kg",)

    def __init__(self, **params: Any):
        self.params = self.spec.bind(params)
        p = self.params
        if not p.mass_min_ratio <= p.initial_mass_ratio <= p.mass_max_ratio:
            from quadopt.errors import ParameterError

            raise ParameterError(f"se3-adaptive: initial_mass_ratio {p.initial_mass_ratio} must lie in "
                                 f"[mass_min_ratio, mass_max_ratio] = [{p.mass_min_ratio}, {p.mass_max_ratio}]")
        self._python: Any = None

    @property
    def commands_body_rates(self) -> bool:
        """True with the jerk feed-forward (roll and pitch rates); otherwise only the yaw rate."""
        return bool(self.params.feedforward)

    def _packed(self, setup: ControlSetup) -> np.ndarray:
        p = self.params
        t_max = setup.limits.thrust_fraction * setup.model.max_thrust
        return np.concatenate([pack_se3(p), [p.adaptation_gain, p.adaptation_zero, p.mass_min_ratio,
                                             p.mass_max_ratio, setup.dt, t_max]])

    def compiled(self, setup: ControlSetup) -> CompiledController:
        """The compiled path: :func:`adaptive_step`, its parameters for ``setup`` and the initial estimate."""
        return CompiledController(step=adaptive_step, params=self._packed(setup),
                                  state0=np.array([self.params.initial_mass_ratio * setup.model.mass]),
                                  log_names=self.log_names)

    def start(self, setup: ControlSetup, reference: np.ndarray) -> None:
        """Python path (the same law): prepare for ``setup`` and the ``reference`` rows."""
        from quadopt.control import pack_model

        cc = self.compiled(setup)
        self._python = (pack_model(setup.model), cc.params, cc.state0.copy(), np.ascontiguousarray(reference))

    def step(self, k: int, t: float, state: FlightState) -> tuple[Command, np.ndarray]:
        """Python path: the command at tick ``k`` (time ``t``, s) from ``state``, and the estimate."""
        model, params, cstate, reference = self._python
        meas = np.ascontiguousarray(np.concatenate([state.position, state.velocity, state.attitude,
                                                    state.body_rates]), dtype=float)
        out = np.empty(CMD_SIZE)
        adaptive_step(float(t), meas, reference[k], model, params, cstate, out)
        return (Command(thrust=float(out[0]), attitude=out[1:5].copy(), body_rates=out[5:8].copy(),
                        mode=CommandMode(int(out[8]))), cstate[:1].copy())
