"""The agent's exceptions: one root, specific subclasses, messages that say how to fix it.

`agent/` never imports `elden_kitchen`, so it has its own root; the CLI commands that call the agent
translate these into the product's `ConfigError`.
"""

from __future__ import annotations


class AgentError(Exception):
    """Root of every error the agent raises on purpose."""


class AgentConfigError(AgentError, ValueError):
    """A configuration value is out of range or inconsistent with another."""


class DatasetError(AgentError, ValueError):
    """A transition dataset is malformed, inconsistent with its spec, or unreadable."""


class MissingAgentDependencyError(AgentError, ImportError):
    """An optional dependency of the agent is not installed; the message gives the install command."""

    def __init__(self, package: str, purpose: str):
        super().__init__(
            f"{purpose} needs {package!r}, which is not installed. "
            'Install it with: pip install "elden-kitchen[agent]"'
        )


def require(module: str, purpose: str):
    """Import an optional dependency or raise MissingAgentDependencyError with the install command."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise MissingAgentDependencyError(module.split(".")[0], purpose) from e
