"""The "hardware" plant: the simulated stand-in for the lab's Crazyflie, in one place, with its reasons.

The report compares the Crazyflie flown in the lab with the course simulator. We stand in for
the hardware with a plant that differs from the controller's model in the ways the report
names or implies (section 2.1 and the discussion) and fly both through the same plan and
trajectory. Every value is an argument of :func:`quadopt.vehicle.make_plant`.

This module is the single home of the mass error behind "the report's offset": ``quadopt
report`` and everything it flies read :data:`HARDWARE_PLANT` (``mass_scale``) and
:meth:`HardwarePlant.altitude_offset_m`; nothing else writes the number.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from quadopt.controllers.se3 import SE3
from quadopt.vehicle import crazyflie2

__all__ = ["HardwarePlant", "HARDWARE_PLANT", "PLANT_PRESETS", "REPORT_KP_Z"]

#: The report's altitude gain K_p,z (equation 6), 1/s^2: the controller's default.
REPORT_KP_Z = float(SE3.spec.defaults()["kp_z"])


def _gravity(gravity: float | None) -> float:
    return crazyflie2().gravity if gravity is None else float(gravity)


@dataclass(frozen=True)
class HardwarePlant:
    """A Crazyflie as the lab flew it, relative to the controller's nominal model.

    Attributes:
        mass_scale: true mass / the mass the controller uses. The report blames the 0.10-0.15 m
            altitude offset on "an incorrect approximation of the quadrotor's mass" (section 6).
            Under the PD law (no integrator) the hover offset is g (m_true/m_model - 1) / K_p,z
            (:meth:`altitude_offset_m`); :meth:`mass_scale_for_offset` inverts it, and ``quadopt
            report`` prints the ratios the report's band asks for. 1.13 sits inside that band
            (a 30 g model against a 33.9 g vehicle, plausible for a battery, markers and a mount
            left off the 30 g figure).
        mocap_noise_m: Vicon position noise, m (std per axis). Vicon reports sub-millimetre
            noise in a calibrated volume; 1 mm allows for marker occlusion and vibration.
        mocap_latency_s: motion capture -> ROS -> offboard controller -> Crazyradio delay, s.
            Published Crazyflie/Vicon/ROS stacks measure 10-30 ms; 20 ms is the middle.
        motor_time_constant: rotor-speed lag of the flown vehicle, s. The model's 0.03 s is the
            nominal; a worn, warm brushed motor on a draining battery is slower, and Foerster's
            step tests (ETH 2015) measure up to 0.07 s. 0.05 s.
    """

    mass_scale: float = 1.13
    mocap_noise_m: float = 0.001
    mocap_latency_s: float = 0.02
    motor_time_constant: float = 0.05

    def as_plant(self) -> dict[str, float]:
        """The plant overrides (keys of :data:`quadopt.vehicle.PLANT_KEYS`)."""
        return asdict(self)

    def nominal_plant(self) -> dict[str, float]:
        """The overrides that give the nominal plant (every key at the model's value): the values
        each factor takes when it is switched off in :meth:`only`."""
        v = crazyflie2()
        return {"mass_scale": 1.0, "mocap_noise_m": 0.0, "mocap_latency_s": 0.0,
                "motor_time_constant": v.motor_time_constant}

    def only(self, *keys: str) -> HardwarePlant:
        """This plant with every factor but ``keys`` at its nominal value (a one-factor variant).

        Raises:
            KeyError: a key that is not a field of this plant.
        """
        unknown = sorted(set(keys) - set(self.as_plant()))
        if unknown:
            raise KeyError(f"hardware plant: unknown factor(s) {unknown}; known: {sorted(self.as_plant())}")
        nominal = self.nominal_plant()
        return replace(self, **{k: v for k, v in nominal.items() if k not in keys})

    def altitude_offset_m(self, kp_z: float = REPORT_KP_Z, gravity: float | None = None) -> float:
        """The hover altitude offset the mass error causes under the PD law, m (positive: sags).

        Args:
            kp_z: altitude gain, 1/s^2.
            gravity: m/s^2 (None: the vehicle model's).
        """
        return _gravity(gravity) * (self.mass_scale - 1.0) / kp_z

    @staticmethod
    def mass_scale_for_offset(offset_m: float, kp_z: float = REPORT_KP_Z, gravity: float | None = None) -> float:
        """The mass ratio whose PD hover offset is ``offset_m`` (the inverse of :meth:`altitude_offset_m`).

        Args:
            offset_m: hover offset, m (positive: sags).
            kp_z: altitude gain, 1/s^2.
            gravity: m/s^2 (None: the vehicle model's).
        """
        return 1.0 + offset_m * kp_z / _gravity(gravity)


#: The plant ``quadopt report`` flies as "hardware".
HARDWARE_PLANT = HardwarePlant()

#: Named plants a study may sweep (``[sweep] plant = ["nominal", "hardware-like"]``): their
#: overrides of quadopt.vehicle.make_plant; ``plant.KEY`` entries of a study refine them.
PLANT_PRESETS: dict[str, dict[str, float]] = {"nominal": {}, "hardware-like": HARDWARE_PLANT.as_plant()}
