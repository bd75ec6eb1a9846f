"""Sensors: encoders, velocity sensors and the distorted camera; faults; seeded noise."""

from ftaic.sensors.camera import DistortedCamera, barrel_distortion, barrel_distortion_jacobian
from ftaic.sensors.faults import FAULT_KINDS, SENSORS, ScheduledFault
from ftaic.sensors.reading import Reading
from ftaic.sensors.suite import SensorRun, SensorSuite

__all__ = [
    "FAULT_KINDS",
    "SENSORS",
    "DistortedCamera",
    "Reading",
    "ScheduledFault",
    "SensorRun",
    "SensorSuite",
    "barrel_distortion",
    "barrel_distortion_jacobian",
]
