"""kinemimic: program a small humanoid robot by moving in front of a camera.

The names below are the public API; each is imported on first use, so ``import kinemimic`` stays light::

    import kinemimic as km

    robot = km.RobotModel.load("mbot")
    motion = km.Pipeline(robot).run(km.load("recording.csv")).motion
    motion.save("take.npz")
"""

from __future__ import annotations

import importlib
import logging
from typing import Any

from kinemimic.errors import (
    ConfigError,
    InputFormatError,
    KinemimicError,
    LinkError,
    MissingExtraError,
    RobotProfileError,
)

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

#: public name -> the module that defines it
_LAZY = {
    "BalanceSettings": "kinemimic.balance",
    "JointCommand": "kinemimic.motion",
    "Motion": "kinemimic.motion",
    "Pipeline": "kinemimic.pipeline",
    "PipelineSettings": "kinemimic.pipeline",
    "RobotModel": "kinemimic.robot",
    "Runtime": "kinemimic.runtime",
    "RuntimeSettings": "kinemimic.runtime",
    "Skeleton": "kinemimic.skeleton",
    "SkeletonSequence": "kinemimic.skeleton",
    "load": "kinemimic.sources",
    "parse_sink": "kinemimic.sinks",
    "parse_source": "kinemimic.sources.live",
    "simulate_motion": "kinemimic.sim",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'kinemimic' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "ConfigError",
    "InputFormatError",
    "KinemimicError",
    "LinkError",
    "MissingExtraError",
    "RobotProfileError",
    "__version__",
    *_LAZY,
]
