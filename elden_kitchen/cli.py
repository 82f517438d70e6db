"""The `elden-kitchen` console script: one entry point, one subcommand per job.

Each subcommand is a module with a frozen dataclass config (its field docstrings, given as
`field(metadata={"help": ...})`, are the `--help`) and a `run(config) -> int` function.
Modules are imported only when their subcommand runs, so `elden-kitchen --help` stays fast and
optional dependencies (torch, rerun, ray) are needed only by the commands that use them.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import importlib
import os
import sys
import types
import typing
import warnings
from collections.abc import Sequence

from .errors import EldenKitchenError

# name -> (module, one-line description). Each module defines `Config` and `run(config) -> int`.
COMMANDS: dict[str, tuple[str, str]] = {
    "quickstart": (
        "elden_kitchen.commands.quickstart",
        "a short ELDEN training run on the kitchen's lowest task rung that shows learning in minutes (the main job)",
    ),
    "demo": ("elden_kitchen.commands.demo", "run the scripted policy on a few kitchens and print its skills"),
    "render": ("elden_kitchen.commands.render", "render a randomized scene to PNG and print its summary"),
    "eval-detection": (
        "elden_kitchen.commands.eval_detection",
        "train every local-dependency detector on one dataset and report ROC AUC / F1",
    ),
    "record": (
        "elden_kitchen.commands.record",
        "run a policy in Kitchen-v0 and write every control step to a rerun .rrd",
    ),
    "replay": ("elden_kitchen.commands.replay", "open a .rrd recording in the rerun viewer, or summarize it"),
    "train": ("elden_kitchen.commands.train", "PPO with ELDEN's intrinsic reward or a baseline, on CPU"),
    "sweep": ("elden_kitchen.commands.sweep", "methods x seeds of train on Ray, and their comparison"),
    "evaluate": ("elden_kitchen.commands.evaluate", "success rate and stage of a policy, seeded episodes"),
}


def _field_type(tp) -> tuple[type, bool]:
    """(element type, is_list) for a dataclass field annotation."""
    origin = typing.get_origin(tp)
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if origin in (typing.Union, types.UnionType) and len(args) == 1:
        return _field_type(args[0])
    if origin in (tuple, list):
        return args[0] if args else str, True
    if origin is typing.Literal:
        return type(args[0]), False
    return tp, False


def _with_default(help_: str, default: object) -> str:
    """The help text with its default appended, unless the text already says what the default is."""
    return help_ if "(default" in help_ else f"{help_} (default: {default})"


def add_dataclass_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp, is_list = _field_type(hints[f.name])
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else None
        if default is None and f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        help_ = f.metadata.get("help", "")
        choices = f.metadata.get("choices")
        if typing.get_origin(hints[f.name]) is typing.Literal:
            choices = list(typing.get_args(hints[f.name]))
        if f.metadata.get("positional"):
            parser.add_argument(
                f.name, type=tp, help=help_, nargs="?" if default is not None else None, default=default
            )
        elif tp is bool:
            parser.add_argument(
                flag,
                action=argparse.BooleanOptionalAction,
                default=default,
                help=_with_default(help_, default),
            )
        else:
            parser.add_argument(
                flag,
                type=tp,
                default=default,
                choices=choices,
                nargs="+" if is_list else None,
                help=_with_default(help_, default),
            )


def config_from_args(cls: type, ns: argparse.Namespace):
    hints = typing.get_type_hints(cls)
    kw = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        v = getattr(ns, f.name)
        if v is not None and typing.get_origin(hints[f.name]) is tuple:
            v = tuple(v)
        kw[f.name] = v
    return cls(**kw)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="elden-kitchen", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, desc) in COMMANDS.items():
        sub.add_parser(name, help=desc, add_help=False)
    return p


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"elden-kitchen: warning: {message}", file=sys.stderr if file is None else file)


def _stdout_gone() -> int:
    """The reader of our stdout went away (`... | head`): stop quietly, as Unix tools do."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush does not fail again
    except (OSError, ValueError):
        pass
    return 128 + 13  # killed by SIGPIPE, the shell's code for it


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0
    name = argv[0]
    if name not in COMMANDS:
        top.error(f"unknown command {name!r}; valid commands: {', '.join(COMMANDS)}")
    module_name, desc = COMMANDS[name]
    showwarning = warnings.showwarning
    warnings.showwarning = _one_line_warning
    try:
        module = importlib.import_module(module_name)
        parser = argparse.ArgumentParser(prog=f"elden-kitchen {name}", description=desc)
        add_dataclass_arguments(parser, module.Config)
        ns = parser.parse_args(argv[1:])
        config = config_from_args(module.Config, ns)
        return int(module.run(config) or 0)
    except EldenKitchenError as e:
        print(f"elden-kitchen {name}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return _stdout_gone()
    except OSError as e:  # the machine said no: disk full, permission denied, read-only file system
        if e.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOENT,
                           errno.EISDIR, errno.ENOTDIR, errno.EEXIST):  # fmt: skip
            raise
        where = f" ({e.filename})" if e.filename else ""
        print(f"elden-kitchen {name}: error: {e.strerror or e}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"elden-kitchen {name}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = showwarning


if __name__ == "__main__":
    raise SystemExit(main())
