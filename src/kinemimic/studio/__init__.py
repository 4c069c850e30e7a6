"""The motion studio (``kinemimic studio``): a web page to see, record, edit, check and play a robot's motions.

:class:`~kinemimic.studio.app.Studio` is the app (needs the ``studio`` extra: viser); the 3D view is in
:mod:`kinemimic.studio.scene`, live imitation and playback in :mod:`kinemimic.studio.live`.
"""

from __future__ import annotations

__all__ = ["Studio"]


def __getattr__(name: str) -> object:
    if name == "Studio":
        from kinemimic.studio.app import Studio

        return Studio
    raise AttributeError(name)
