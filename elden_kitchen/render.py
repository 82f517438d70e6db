"""Moved to `elden_kitchen.viz.render` (issue 16); this old import path is that same module."""

import sys

from .viz import render as _module

sys.modules[__name__] = _module
