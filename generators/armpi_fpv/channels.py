"""What an ArmPi run records: the channel table, the label classes and the extra arrays, in column order.

The first 18 channels are the paper's inputs as the real bus reports them (the same names and units as the real
recordings of :mod:`generators.armpi_fpv.recorded.real`); the simulator adds the unquantised truth and the winding heat.
"""

from __future__ import annotations

from dtsim.system import Channel, ClassInfo, Extra
from generators.armpi_fpv.config import FAULT_CLASS
from generators.armpi_fpv.kinematics import SERVO_IDS


def bus_channels(how: str, source: str, temperature: str = "servo temperature") -> list[Channel]:
    """The 18 bus channels ``position_k``, ``voltage_k``, ``temperature_k`` (k = servo ID 1..6), in that order.

    Args:
        how: appended to each description (e.g. ``as read from the bus``).
        source: source template with ``{k}`` (servo ID) and ``{quantity}`` fields.
        temperature: what the temperature reading is.
    """
    quantities = (("position", "units", "servo position register (0-1000, 0.24 deg/unit)"),
                  ("voltage", "mV", "servo supply voltage"), ("temperature", "degC", temperature))
    out = []
    for quantity, unit, what in quantities:
        out += [Channel(f"{quantity}_{k}", unit, f"servo {k} {what}, {how}", source.format(k=k, quantity=quantity),
                        quantity) for k in SERVO_IDS]
    return out


def sim_channels() -> list[Channel]:
    """All 42 channels of a simulated run: the 18 bus readings, then joint angle, true voltage and temperature, heat."""
    truth = [Channel(f"position_rad_{k}", "rad", f"servo {k} joint angle (true)", f"jointpos sensor q_{k}",
                     "position_rad") for k in SERVO_IDS]
    truth += [Channel(f"voltage_true_{k}", "mV", f"servo {k} supply voltage before read noise and quantisation",
                      "supply model", "voltage_true") for k in SERVO_IDS]
    truth += [Channel(f"temperature_true_{k}", "degC", f"servo {k} sensor-node temperature before quantisation",
                      "thermal model (servo_model)", "temperature_true") for k in SERVO_IDS]
    truth += [Channel(f"heat_w_{k}", "W", f"servo {k} heat of the calibrated model over the sample interval",
                      "servo_model terms of the simulated bus readings and motion", "heat") for k in SERVO_IDS]
    return bus_channels("as read from the bus", "servo_{k}", "servo temperature (sensor node)") + truth


def sim_classes(kind: str) -> list[ClassInfo]:
    """Class 0 normal, class 1 the motor-6 fault of ``kind`` (``eq1``: overheat, ``stall``: stall)."""
    return [ClassInfo(0, "normal", {"kind": "none"}),
            ClassInfo(FAULT_CLASS, f"motor6_{'stall' if kind == 'stall' else 'overheat'}",
                      {"kind": kind, "joint": "servo_6"})]


#: The extra array of an Eq. 1 run.
TEMPERATURE_6_CLEAN = Extra(
    "temperature_6_clean", "degC",
    "(n_steps,) float32: servo 6 case temperature before the Eq. 1 injection (temperature_true_6 without the "
    "injected profile); present in runs with eq1 events")
