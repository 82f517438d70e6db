"""Moved to `elden_kitchen.viz.recording` (issue 16); this old import path is that same module."""

import sys

from .viz import recording as _module

sys.modules[__name__] = _module
