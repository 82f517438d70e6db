"""The project's exceptions: one root, specific subclasses, messages that say how to fix it."""

from __future__ import annotations

from collections.abc import Iterable


class EldenKitchenError(Exception):
    """Root of every error this package raises on purpose."""


class ConfigError(EldenKitchenError, ValueError):
    """A configuration value is out of range or inconsistent with another."""


class InvalidNameError(EldenKitchenError, KeyError):
    """A name (body, joint, site, factor, method, ...) that does not exist; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]):
        self.kind, self.name, self.valid = kind, name, sorted(valid)
        super().__init__(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(self.valid) or '(none)'}")

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0])


class InvalidActionError(EldenKitchenError, ValueError):
    """An action outside the action space, or a non-finite one."""


class PhysicsError(EldenKitchenError, RuntimeError):
    """The simulation became unstable (MuJoCo warning, NaN or infinite state)."""


class MissingDependencyError(EldenKitchenError, ImportError):
    """An optional dependency is not installed; the message gives the exact install command."""

    def __init__(self, package: str, extra: str, purpose: str):
        super().__init__(
            f"{purpose} needs {package!r}, which is not installed. "
            f'Install it with: pip install "elden-kitchen[{extra}]"'
        )


def require(module: str, extra: str, purpose: str):
    """Import an optional dependency or raise MissingDependencyError with the install command."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise MissingDependencyError(module.split(".")[0], extra, purpose) from e
