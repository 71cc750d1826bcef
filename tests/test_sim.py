"""Closed-loop simulator: the report's step response, the mass-error offset, rates, collisions, divergence."""

from __future__ import annotations

import numpy as np
import pytest

from quadopt.control import AttitudeLoop
from quadopt.controllers.se3 import SE3
from quadopt.dynamics import hover_state
from quadopt.errors import ParameterError
from quadopt.sim import FlightStatus, SimConfig, simulate, simulate_batch
from quadopt.step import step_response
from quadopt.trajectory import hover, line
from quadopt.vehicle import crazyflie2, make_plant
from quadopt.world import World

CF = crazyflie2()


def test_report_step_response_in_y() -> None:
    r = step_response("y", 1.0)
    i = r.info
    assert r.flight.success
    # the report: rise ~1.6 s, settling ~2.5 s, overshoot ~1 %, steady-state error < 1.5 %
    assert 1.3 < i.rise_time_s < 1.8
    assert 2.2 < i.settling_time_s < 3.0
    assert i.overshoot_pct < 5.0
    assert abs(i.steady_state_error_pct) < 1.5
    # second method: the linearised 4th-order model (position loop around the attitude loop)
    assert i.rise_time_s == pytest.approx(r.linear.rise_time_s, abs=0.02)
    assert i.settling_time_s == pytest.approx(r.linear.settling_time_s, abs=0.05)
    # the ideal critically damped loop (wn = sqrt 5): rise 3.36/wn, settling 5.83/wn
    assert r.ideal.rise_time_s == pytest.approx(3.3577 / np.sqrt(5), abs=0.005)
    assert r.ideal.settling_time_s == pytest.approx(5.8335 / np.sqrt(5), abs=0.015)


def test_small_step_matches_linear_model_in_x() -> None:
    r = step_response("x", 0.05)
    err = np.abs(r.flight.position[:, 0] - r.linear_response)
    assert err.max() < 0.02 * 0.05


def test_heavier_plant_altitude_offset() -> None:
    """A proportional loop holds a heavier vehicle low by g (m_plant/m_model - 1) / Kp_z."""
    f = simulate(hover([0, 0, 1], 10.0), plant=make_plant(mass_scale=1.11), config=SimConfig(settle_time_s=0))
    offset = 1.0 - f.position[f.t > 9.0, 2].mean()
    expected = CF.gravity * 0.11 / SE3().params.kp_z
    assert offset == pytest.approx(expected, rel=0.05)
    assert offset == pytest.approx(0.098, abs=0.005)


def test_weaker_rotors_altitude_offset() -> None:
    """Rotors giving k times the modelled thrust: k (m g + m Kp e) = m g, so e = g (1/k - 1) / Kp_z."""
    k = 0.92
    f = simulate(hover([0, 0, 1], 10.0), plant=make_plant(thrust_scale=k), config=SimConfig(settle_time_s=0))
    offset = 1.0 - f.position[f.t > 9.0, 2].mean()
    assert offset == pytest.approx(CF.gravity * (1 / k - 1) / SE3().params.kp_z, rel=0.02)


def test_linear_drag_lag_at_constant_speed() -> None:
    """Unmodelled drag D at speed v is balanced by the position loop alone: lag = D v / (m Kp)."""
    drag, speed = 0.01, 0.5
    traj = line([0, 0, 1], [speed * 8.0, 0, 1], 8.0)
    f = simulate(traj, plant=make_plant(drag_xy=drag), config=SimConfig(settle_time_s=0))
    late = (f.t > 5.0) & (f.t < 8.0)
    lag = f.position_error[late, 0]
    assert lag.mean() == pytest.approx(drag * speed / (CF.mass * SE3().params.kp_xy), rel=0.02)
    assert np.ptp(lag) < 1e-3  # steady
    no_drag = simulate(traj, config=SimConfig(settle_time_s=0))
    assert np.abs(no_drag.position_error[late, 0]).max() < 1e-3


def test_plant_keys_are_checked() -> None:
    with pytest.raises(ParameterError, match="unknown plant key"):
        make_plant(mas_scale=1.1)
    with pytest.raises(ParameterError, match="exclusive"):
        make_plant(mass=0.03, mass_scale=1.1)
    with pytest.raises(ParameterError, match="thrust_scale"):
        make_plant(thrust_scale=0.0)
    p = make_plant(mass=0.033, drag_xy=0.01, drag_z=0.02, mocap_latency_s=0.004)
    assert p.vehicle.mass == 0.033 and p.vehicle.drag == (0.01, 0.01, 0.02) and p.mocap.latency_s == 0.004
    assert make_plant().vehicle.mass == CF.mass  # the model itself is unchanged


def test_rate_invariance() -> None:
    """Physics at 1 kHz and 4 kHz fly the same trajectory (the controller rates are unchanged)."""
    traj = line([0, 0, 1], [1.0, 0.5, 1.2], 3.0)
    a = simulate(traj, config=SimConfig(physics_rate_hz=1000))
    b = simulate(traj, config=SimConfig(physics_rate_hz=4000))
    assert np.abs(a.position - b.position).max() < 1e-6


def test_collision_with_a_wall() -> None:
    w = World.from_dict({"bounds": {"extents": [-1, 5, -1, 1, 0, 2]}, "blocks": [{"extents": [2, 2.2, -1, 1, 0, 2]}]})
    f = simulate(line([0, 0, 1], [4, 0, 1], 4.0), world=w)
    assert f.status is FlightStatus.COLLISION
    assert "obstacle" in f.message
    assert f.position[-1, 0] < 2.0 + 1e-9
    assert f.end_time_s == pytest.approx(2.0, abs=0.15)  # the reference reaches x = 2 m at t = 2 s


def test_a_zero_thickness_wall_is_not_skipped() -> None:
    """The planner treats a flat block as solid; so does the simulator, whatever the step length."""
    w = World.from_dict({"bounds": {"extents": [-1, 5, -1, 1, 0, 2]}, "blocks": [{"extents": [2, 2, -1, 1, 0, 2]}]})
    for rate in (1000.0, 100.0):  # at 100 Hz physics the vehicle moves centimetres per step
        f = simulate(line([0, 0, 1], [4, 0, 1], 2.0), world=w,
                     config=SimConfig(physics_rate_hz=rate, attitude_rate_hz=100.0))
        assert f.status is FlightStatus.COLLISION and "obstacle" in f.message
        assert f.position[-1, 0] <= 2.0


def _slab_hit(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Independent slab test: does the segment a -> b touch the closed box [lo, hi]?"""
    t0, t1 = 0.0, 1.0
    for i in range(3):
        d = b[i] - a[i]
        if d == 0.0:
            if not lo[i] <= a[i] <= hi[i]:
                return False
            continue
        ta, tb = sorted(((lo[i] - a[i]) / d, (hi[i] - a[i]) / d))
        t0, t1 = max(t0, ta), min(t1, tb)
        if t0 > t1:
            return False
    return True


def test_collision_is_the_first_physics_step_that_touches() -> None:
    """The flight with a world is the flight without one up to the first RK4 step whose straight
    segment touches a block or leaves the bounds (found by replaying the last offboard period
    step by step with the public onboard loop and RK4 step, and testing every block); the impact
    point is where that step meets the surface, and the flight's clearance is at most zero."""
    from quadopt.control import Command, attitude_control
    from quadopt.dynamics import rk4_step
    from quadopt.metrics import flight_clearance

    rng = np.random.default_rng(7)
    blocks = []
    for _ in range(24):
        c = rng.uniform([0.5, -1.5, 0.2], [4.5, 1.5, 2.5])
        h = rng.uniform(0.0, 0.3, 3) * (rng.random(3) > 0.2)  # some blocks flat in an axis
        blocks.append({"extents": [c[0] - h[0], c[0] + h[0], c[1] - h[1], c[1] + h[1], c[2] - h[2], c[2] + h[2]]})
    w = World.from_dict({"bounds": {"extents": [-1, 5.2, -2, 2, 0, 3]}, "blocks": blocks})
    cfg = SimConfig(settle_time_s=0.5)
    dt = 1.0 / cfg.physics_rate_hz
    seen = {"completed": 0, "obstacle": 0, "bounds": 0}
    for _ in range(40):
        a, b = rng.uniform([0, -1.8, 0.3], [0.3, 1.8, 2.7]), rng.uniform([3.5, -1.8, 0.3], [5.5, 1.8, 2.7])
        traj = line(a, b, rng.uniform(2.0, 5.0))
        free = simulate(traj, config=cfg)
        hit = simulate(traj, config=cfg, world=w)
        n = hit.t.size
        np.testing.assert_array_equal(hit.position, free.position[:n])
        if hit.status is FlightStatus.COMPLETED:
            assert n == free.t.size and hit.impact_position is None
            # no chord between logged positions crosses a block shrunk by 1 mm (the path between
            # two ticks is within micrometres of the chord)
            for lo, hi in zip(w.blocks_lower + 1e-3, w.blocks_upper - 1e-3):
                if np.all(lo <= hi):
                    assert not any(_slab_hit(p, q, lo, hi) for p, q in zip(hit.position[:-1], hit.position[1:]))
            seen["completed"] += 1
            continue
        assert hit.status is FlightStatus.COLLISION
        k = n - 1  # the period the collision is in
        x = np.concatenate([free.position[k], free.velocity[k], free.attitude[k], free.body_rates[k],
                            free.rotor_speeds[k]])
        cmd = Command(thrust=free.thrust_cmd[k], attitude=free.attitude_cmd[k], body_rates=free.body_rate_cmd[k])
        want = None
        for j in range(cfg.attitude_substeps):
            ncmd = attitude_control(x[6:10], x[10:13], cmd, CF)
            for s in range(cfg.physics_substeps):
                p0, x = x[0:3].copy(), rk4_step(x, ncmd, CF, dt)
                out = bool(np.any(x[0:3] < w.bounds_lower) or np.any(x[0:3] > w.bounds_upper))
                touch = any(_slab_hit(p0, x[0:3], lo, hi) for lo, hi in zip(w.blocks_lower, w.blocks_upper))
                if want is None and (out or touch):
                    want = (j * cfg.physics_substeps + s + 1, "bounds" if out else "obstacle", p0, x[0:3].copy())
        assert want is not None, "the collision is in the last logged period"
        assert hit.end_time_s == pytest.approx(hit.t[k] + want[0] * dt, abs=1e-12)
        assert want[1] in hit.message
        # the impact point is where that step first meets the surface (bisection on the step with the
        # independent slab test, or on leaving the bounds); clear before it, the clearance is 0 there
        p0, p1 = want[2], want[3]

        def touches(s_: float, p0=p0, p1=p1, want=want) -> bool:
            q = p0 + s_ * (p1 - p0)
            if want[1] == "bounds":
                return bool(np.any(q < w.bounds_lower) or np.any(q > w.bounds_upper))
            return any(_slab_hit(p0, q, lo, hi) for lo, hi in zip(w.blocks_lower, w.blocks_upper))

        lo_s, hi_s = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo_s + hi_s)
            lo_s, hi_s = (lo_s, mid) if touches(mid) else (mid, hi_s)
        np.testing.assert_allclose(hit.impact_position, p0 + hi_s * (p1 - p0), rtol=0, atol=1e-9)
        assert f"near {(np.round(hit.impact_position, 3) + 0.0).tolist()}" in hit.message
        assert abs(float(w.clearance(hit.impact_position))) < 1e-9 < float(w.clearance(hit.position).min())
        assert flight_clearance(hit, w) == min(float(w.clearance(hit.impact_position)), 0.0)
        seen[want[1]] += 1
    assert min(seen.values()) >= 4, seen


def test_leaving_the_bounds_is_a_collision() -> None:
    w = World.empty([-1, 1, -1, 1, 0, 2])
    f = simulate(line([0, 0, 1], [3, 0, 1], 3.0), world=w)
    assert f.status is FlightStatus.COLLISION and "bounds" in f.message


def test_divergence_ends_the_flight_with_a_status() -> None:
    bad = AttitudeLoop(k_r=(5e4, 5e4, 5e4), k_w=(0.0, 0.0, 0.0))  # undamped, too stiff for 500 Hz
    x0 = hover_state(np.array([0.0, 0, 1]), CF)
    x0[10] = 1.0
    f = simulate(hover([0, 0, 1], 5.0), loop=bad, x0=x0)
    assert f.status is FlightStatus.DIVERGED
    assert "ran away" in f.message or "NaN" in f.message


def test_batch_equals_serial() -> None:
    trajs = [line([0, 0, 1], [1, k * 0.2, 1], 2.0) for k in range(5)]
    plants = [make_plant(mocap_noise_m=0.002, mass_scale=1 + 0.02 * k) for k in range(5)]
    batch = simulate_batch(trajs, plants=plants, seeds=list(range(5)))
    for k in range(5):
        one = simulate(trajs[k], plant=plants[k], seed=k)
        np.testing.assert_array_equal(batch[k].position, one.position)


def test_noise_is_seeded() -> None:
    p = make_plant(mocap_noise_m=0.005)
    a = simulate(hover([0, 0, 1], 2.0), plant=p, seed=3)
    b = simulate(hover([0, 0, 1], 2.0), plant=p, seed=3)
    c = simulate(hover([0, 0, 1], 2.0), plant=p, seed=4)
    np.testing.assert_array_equal(a.position, b.position)
    assert np.abs(a.position - c.position).max() > 0
    resid = a.measured_position - a.position
    assert np.std(resid) == pytest.approx(0.005, rel=0.15)


def test_latency_delays_the_measurement() -> None:
    p = make_plant(mocap_latency_s=0.03)
    f = simulate(line([0, 0, 1], [2, 0, 1], 2.0), plant=p)
    assert f.success
    # the controller sees the position of 30 ms (3 position ticks) earlier
    np.testing.assert_allclose(f.measured_position[10:], f.position[7:-3], atol=1e-12)


def test_bad_config_and_initial_state() -> None:
    with pytest.raises(ParameterError, match="integer multiple"):
        SimConfig(physics_rate_hz=1000, attitude_rate_hz=300)
    with pytest.raises(ParameterError, match="x0"):
        simulate(hover([0, 0, 1], 1.0), x0=np.full(17, np.nan))
    with pytest.raises(ParameterError, match="seeds must be integers >= 0"):
        simulate(hover([0, 0, 1], 1.0), plant=make_plant(mocap_noise_m=0.01), seed=-1)


def test_preroll_starts_a_heavier_plant_at_its_steady_offset() -> None:
    """After a pre-roll hover the mission starts g (m_p/m_m - 1)/Kp_z low, not at the start point."""
    from quadopt.pipeline import FlyConfig, fly

    offset = CF.gravity * 0.13 / SE3().params.kp_z
    without = fly(FlyConfig(trajectory="bangbang", plant={"mass_scale": 1.13}))
    rolled = fly(FlyConfig(trajectory="bangbang", plant={"mass_scale": 1.13}, preroll_s=4.0))
    start_z = without.problem.start[2]
    assert without.flight.position[0, 2] == pytest.approx(start_z, abs=1e-12)
    assert start_z - rolled.flight.position[0, 2] == pytest.approx(offset, rel=0.02)
    assert np.abs(rolled.flight.velocity[0]).max() < 0.01  # settled, not falling


def test_the_impact_point_is_on_the_surface_the_step_meets() -> None:
    from quadopt.sim import _COLLISION, _OUT_OF_BOUNDS, _impact_point

    wlo, whi = np.zeros(3), np.array([2.0, 2.0, 2.0])
    blo, bhi = np.array([[1.0, 0.0, 0.0], [1.5, 0.0, 0.0]]), np.array([[1.0, 2.0, 2.0], [1.6, 2.0, 2.0]])

    def at(a, b, code):
        return _impact_point(np.array([*a, *b], dtype=float), code, blo, bhi, wlo, whi)

    p = at([0.7, 1.0, 1.0], [1.3, 1.1, 1.0], _COLLISION)  # through the zero-thickness wall at x = 1
    assert p[0] == 1.0 and p[1] == pytest.approx(1.05)
    p = at([1.2, 0.5, 0.5], [1.8, 0.5, 0.5], _COLLISION)  # into the second block's face at x = 1.5
    assert p[0] == 1.5
    assert at([1.55, 1.0, 1.0], [1.58, 1.0, 1.0], _COLLISION).tolist() == [1.55, 1.0, 1.0]  # starts inside
    p = at([1.8, 1.9, 1.0], [1.8, 2.3, 1.0], _OUT_OF_BOUNDS)  # out through y = 2, exactly on it
    assert p[1] == 2.0 and p[0] == 1.8
    assert at([-0.05, 1.0, 1.0], [-0.04, 1.0, 1.5], _OUT_OF_BOUNDS).tolist() == [-0.05, 1.0, 1.0]  # already out
    assert at([1.0, 1.0, 1.0], [1.1, 1.0, 1.0], 0) is None


def test_a_plant_too_stiff_for_the_rk4_step_is_refused_and_the_limit_is_rk4s() -> None:
    """RK4's amplification 1 + z + z^2/2 + z^3/6 + z^4/24 has modulus 1 at the real z = -2.785...:
    a drag / mass beyond 2.785 / dt is refused (it would blow up and read as a diverged vehicle),
    one within it flies; a faster physics rate admits it; a NaN duration is a ParameterError."""
    from quadopt.sim import RK4_STABILITY_LIMIT

    z = np.linspace(-3.0, -2.5, 500001)
    amp = np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)
    edge = -z[np.flatnonzero(amp <= 1.0)[0]]
    assert edge == pytest.approx(2.7853, abs=1e-4) and RK4_STABILITY_LIMIT <= edge
    v = crazyflie2()
    traj = hover([0.0, 0.0, 1.0], 1.0)
    stiff = make_plant(v, drag=1.05 * RK4_STABILITY_LIMIT / 1e-3 * v.mass)  # just beyond, at 1 kHz
    with pytest.raises(ParameterError, match="too stiff for the physics step: drag_x / mass"):
        simulate(traj, plant=stiff)
    assert simulate(traj, plant=stiff, config=SimConfig(physics_rate_hz=2000.0)).success
    fine = make_plant(v, drag=0.9 * RK4_STABILITY_LIMIT / 1e-3 * v.mass)
    assert simulate(traj, plant=fine).success
    with pytest.raises(ParameterError, match="duration must be positive and finite"):
        simulate(traj, duration=float("nan"))
