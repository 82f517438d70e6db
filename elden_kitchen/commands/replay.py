"""`elden-kitchen replay FILE.rrd`: open a recording in the rerun viewer, or summarize it headless."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from typing import Literal

from ..errors import ConfigError
from ..viz.recording import rerun_module
from ..viz.rrd import Rrd, format_summary


@dataclass(frozen=True)
class Config:
    path: str = field(metadata={"help": "the .rrd file to replay", "positional": True})
    viewer: Literal["auto", "always", "never"] = field(
        default="auto",
        metadata={"help": "open the rerun viewer: auto = when a display exists (DISPLAY / WAYLAND_DISPLAY)"},
    )
    json: bool = field(default=False, metadata={"help": "print the summary as JSON"})


def has_display() -> bool:
    """Whether a viewer window can open here."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(config: Config) -> int:
    if config.viewer == "always" and not has_display():
        raise ConfigError(
            "--viewer always needs a display and there is none (DISPLAY and WAYLAND_DISPLAY are unset); "
            "use --viewer never here, or open the file with `rerun` on a machine with a display"
        )
    rerun_module("replay")
    summary = Rrd(config.path).summary()
    print(json.dumps(summary, indent=2) if config.json else format_summary(summary))
    if config.viewer == "always" or (config.viewer == "auto" and has_display()):
        return subprocess.call([sys.executable, "-m", "rerun", config.path])
    where = "" if has_display() else ", on a machine with a display"
    hint = f"To watch it{where}: rerun {config.path}  (the viewer comes with rerun-sdk)"
    # Keep --json output parseable: the hint goes to stderr there.
    print(hint, file=sys.stderr if config.json else sys.stdout)
    return 0
