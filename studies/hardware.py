"""The "hardware" plant: the simulated stand-in for the lab's Crazyflie, in one place, with its reasons.

The report compares the Crazyflie flown in the lab with the course simulator. We stand in for
the hardware with a plant that differs from the controller's model in the ways the report
names or implies (section 2.1 and the discussion) and fly both through the same plan and
trajectory. Every value is an argument of :func:`quadopt.vehicle.make_plant`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from quadopt.controllers.se3 import SE3
from quadopt.vehicle import crazyflie2

__all__ = ["HardwarePlant", "HARDWARE_PLANT", "REPORT_KP_Z"]

#: The report's altitude gain K_p,z (equation 6), 1/s^2: the controller's default.
REPORT_KP_Z = float(SE3.spec.defaults()["kp_z"])


@dataclass(frozen=True)
class HardwarePlant:
    """A Crazyflie as the lab flew it, relative to the controller's nominal model.

    Attributes:
        mass_scale: true mass / the mass the controller uses. The report blames the 0.10-0.15 m
            altitude offset on "an incorrect approximation of the quadrotor's mass" (section 6).
            Under the PD law (no integrator) the hover offset is g (m_true/m_model - 1) / K_p,z;
            with K_p,z = 11 an offset of 0.10-0.15 m needs a ratio of 1.11-1.17. 1.13 gives
            0.116 m, the middle of the report's range (a 30 g model against a 33.9 g vehicle,
            plausible for a battery, markers and a mount left off the 30 g figure).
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

    def altitude_offset_m(self, kp_z: float = REPORT_KP_Z, gravity: float | None = None) -> float:
        """The hover altitude offset the mass error causes under the PD law, m (positive: sags).

        Args:
            kp_z: altitude gain, 1/s^2.
            gravity: m/s^2 (None: the vehicle model's).
        """
        g = crazyflie2().gravity if gravity is None else gravity
        return g * (self.mass_scale - 1.0) / kp_z


#: The plant ``quadopt report`` flies as "hardware".
HARDWARE_PLANT = HardwarePlant()
