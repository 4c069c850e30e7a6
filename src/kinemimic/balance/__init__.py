"""The balance stage (paper §5): static balance by the ankles alone, on the paper's geometric model.

:class:`Balancer` is the driver (:mod:`.stage`), :class:`BalanceSettings` its settings, :mod:`.kernel` the
compiled per-frame mathematics, :mod:`.imu` the ground's inclination from the IMU (§5.4).
"""

from kinemimic.balance.imu import GroundTilt, ImuSettings
from kinemimic.balance.settings import (
    BalanceSettings,
    ComModel,
    Landing,
    LegTrust,
    SingleSupport,
    Stance,
    settings_from_dict,
)
from kinemimic.balance.stage import DOUBLE, LEFT, RIGHT, SUPPORT_NAMES, Balancer, BalanceResult, BalanceState, smooth01

__all__ = [
    "DOUBLE",
    "LEFT",
    "RIGHT",
    "SUPPORT_NAMES",
    "BalanceResult",
    "BalanceSettings",
    "BalanceState",
    "Balancer",
    "ComModel",
    "GroundTilt",
    "ImuSettings",
    "Landing",
    "LegTrust",
    "SingleSupport",
    "Stance",
    "settings_from_dict",
    "smooth01",
]
