"""Fingertip pressure sensing: the Nano's wire protocol, its stream parser, FSR calibration,
the FSR model the simulator uses, and the serial link that ties them together.

Pure modules: :mod:`.protocol`, :mod:`.parser`, :mod:`.calibration`, :mod:`.fsr_model`.
Transport: :mod:`.link`.  Tool: :mod:`.calibrate` (the ``calibrate_fsr`` executable).
The wire format is described once, in ``firmware/PROTOCOL.md``.
"""

from .calibration import CalibrationConfig, Calibrator, ForceReading, SensorParams
from .link import BackgroundReader, ForceSample, LinkState, SensorLink
from .parser import ParsedSample, ParserStats, StreamParser
from .protocol import BAUD, PROTOCOL_VERSION, DeviceInfo

__all__ = [
    "BAUD",
    "PROTOCOL_VERSION",
    "BackgroundReader",
    "CalibrationConfig",
    "Calibrator",
    "DeviceInfo",
    "ForceReading",
    "ForceSample",
    "LinkState",
    "ParsedSample",
    "ParserStats",
    "SensorLink",
    "SensorParams",
    "StreamParser",
]
