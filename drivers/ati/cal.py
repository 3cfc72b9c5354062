"""ATI calibration files (``.cal``, XML) and the gauge voltage → wrench conversion.

From ``research/hardware_protocols.md`` §3.3: a ``<FTSensor>`` root holds ``<Calibration>``
elements; in each, six ``<UserAxis Name=… values="g0 … g5" max=…/>`` rows form the matrix that
maps gauge volts to force/torque in the file's ``ForceUnits``/``TorqueUnits`` (ATI's own
comment: "use the 'UserAxis' elements to construct the calibration matrix").  Files without
``UserAxis`` rows fall back to ``Axis values / scale`` (ATI's ``BasicMatrix``), which is only
right when ``BasicTransform`` is zero; anything else is refused rather than guessed.

Conversion (ATI's ``ConvertToFT``): ``wrench = M · (V − V_bias)``; the bias voltages are taken
with the tool at rest (:meth:`Calibration.convert`).  Software temperature compensation
(``BiasSlope``/``GainSlope``) is not applied: sensors with ``HWTempComp="True"`` do it in hardware.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from i2snake.errors import ConfigError, InvalidInput

AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
NEWTONS_PER = {
    "N": 1.0,
    "kN": 1000.0,
    "lbf": 4.4482216152605,
    "klbf": 4448.2216152605,
    "kgf": 9.80665,
    "g": 0.00980665,
}
NEWTON_METRES_PER = {
    "N-m": 1.0,
    "Nm": 1.0,
    "N-mm": 1e-3,
    "Nmm": 1e-3,
    "lbf-in": 0.1129848290276167,
    "lbf-ft": 1.3558179483314004,
    "kgf-cm": 0.0980665,
    "kgf-m": 9.80665,
}


@dataclass(frozen=True)
class Calibration:
    """One calibration of a DAQ F/T transducer, in SI.

    Attributes:
        serial: Sensor serial number.
        body_style: e.g. ``Mini40``.
        part_number: Calibration part number, e.g. ``SI-80-4``.
        matrix: 6 × ``gauges`` matrix, volts → (N, N, N, N·m, N·m, N·m).
        max: Rated range per axis (N, N·m).
        gauges: Number of strain gauges (columns).
    """

    serial: str
    body_style: str
    part_number: str
    matrix: np.ndarray
    max: np.ndarray
    gauges: int

    def convert(
        self, volts: np.ndarray, bias: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gauge voltages [V] (minus the bias voltages) → (force [N], torque [N·m])."""
        v = np.asarray(volts, dtype=float).reshape(-1)
        if v.shape != (self.gauges,) or not np.all(np.isfinite(v)):
            raise InvalidInput(f"expected {self.gauges} finite gauge voltages, got {volts!r}")
        if bias is not None:
            v = v - np.asarray(bias, dtype=float).reshape(self.gauges)
        w = self.matrix @ v
        return w[:3], w[3:]


def load_calibration(path: str | Path, index: int = 0) -> Calibration:
    """Parse an ATI ``.cal`` file; :class:`ConfigError` naming the file and element if it is bad."""
    path = Path(path)
    src = str(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise ConfigError(src, "", "file not found") from None
    except ET.ParseError as exc:
        raise ConfigError(src, "", f"invalid XML ({exc})") from None
    if root.tag != "FTSensor":
        raise ConfigError(src, root.tag, "expected an <FTSensor> root element (an ATI .cal file)")
    cals = root.findall("Calibration")
    if not 0 <= index < len(cals):
        raise ConfigError(
            src, "Calibration", f"expected calibration #{index}, the file has {len(cals)}"
        )
    cal = cals[index]
    try:
        gauges = int(root.get("NumGages", "6"))
    except ValueError:
        raise ConfigError(src, "FTSensor.NumGages", "expected an integer") from None
    fu, tu = cal.get("ForceUnits", "N"), cal.get("TorqueUnits", "N-m")
    if fu not in NEWTONS_PER:
        raise ConfigError(
            src, "Calibration.ForceUnits", f"expected one of {', '.join(NEWTONS_PER)}, got {fu!r}"
        )
    if tu not in NEWTON_METRES_PER:
        raise ConfigError(
            src,
            "Calibration.TorqueUnits",
            f"expected one of {', '.join(NEWTON_METRES_PER)}, got {tu!r}",
        )
    rows = {e.get("Name"): e for e in cal.findall("UserAxis")}
    use_user = len(rows) > 0
    if not use_user:
        rows = {e.get("Name"): e for e in cal.findall("Axis")}
        bt = cal.find("BasicTransform")
        if bt is not None and any(
            float(bt.get(k, "0")) != 0.0 for k in ("Dx", "Dy", "Dz", "Rx", "Ry", "Rz")
        ):
            raise ConfigError(
                src,
                "Calibration.BasicTransform",
                "no UserAxis rows and a non-zero BasicTransform: not supported "
                "(use ATI's file with UserAxis rows)",
            )
    M = np.empty((6, gauges))
    mx = np.empty(6)
    kind = "UserAxis" if use_user else "Axis"
    for i, name in enumerate(AXES):
        e = rows.get(name)
        if e is None:
            raise ConfigError(src, f"Calibration.{kind}", f"missing the {name} row")
        try:
            vals = np.array([float(x) for x in e.get("values", "").split()])
            scale = 1.0 if use_user else float(e.get("scale", "1"))
            mx[i] = float(e.get("max", "nan"))
        except ValueError:
            raise ConfigError(
                src, f"Calibration.{kind}[{name}]", "expected numbers in values/max/scale"
            ) from None
        if vals.shape != (gauges,) or not np.all(np.isfinite(vals)) or scale == 0:
            raise ConfigError(
                src, f"Calibration.{kind}[{name}]", f"expected {gauges} finite values"
            )
        unit = NEWTONS_PER[fu] if i < 3 else NEWTON_METRES_PER[tu]
        M[i] = vals / scale * unit
        mx[i] *= unit
    return Calibration(
        serial=root.get("Serial", ""),
        body_style=root.get("BodyStyle", ""),
        part_number=cal.get("PartNumber", ""),
        matrix=M,
        max=mx,
        gauges=gauges,
    )
