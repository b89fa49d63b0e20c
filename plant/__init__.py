"""The hexacopter's physical world (thesis chapter 2): rigid body, rotors, motors, battery, sensors.

Leaf package: imports nothing else of ours. Entry point::

    import plant
    hx = plant.Hexacopter(params=plant.params.HEXA_XL, seed=0, rate_hz=1000)
    hx.set_motor_setpoints([120] * 6)
    hx.advance_to(1.0)
    volts = hx.sensors.all_volts(hx.time_s)  # by ADC channel (plant.sensors)

Conventions (body x fwd / y right / z down, earth NED, motor numbering and
spin) are in ``plant.params`` and ``docs/plant.md``.
"""

import accel as _accel

_accel.enable()  # the compiled build of the hot modules, when it matches the sources

from plant import events, params, sensors  # noqa: E402 (after enabling the compiled build)
from plant.events import AngularAcceleration, BodyAcceleration, RotorEffectiveness, Wind  # noqa: E402
from plant.hexacopter import Hexacopter, Truth  # noqa: E402
from plant.sensors import SENSOR_CHANNELS  # noqa: E402

__all__ = [
    "AngularAcceleration",
    "BodyAcceleration",
    "Hexacopter",
    "RotorEffectiveness",
    "SENSOR_CHANNELS",
    "Truth",
    "Wind",
    "events",
    "params",
    "sensors",
]
