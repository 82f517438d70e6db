"""Moved to `elden_kitchen.viz.dependency_views` (issue 16); this old import path is that same module."""

import sys

from .viz import dependency_views as _module

sys.modules[__name__] = _module
