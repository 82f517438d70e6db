"""The factor spec: the machine-readable description of a factored state.

A state is a set of named factors (eef, gripper, butter, ...), each a few named variables.
The spec drives the Dict observation space, flattening, the agent's per-factor encoders and the plots;
nothing else hard-codes indices. Categorical variables occupy one slot holding the class index.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .agent.spec import FactorSizes
from .errors import ConfigError, InvalidNameError

Kind = Literal["continuous", "categorical"]


@dataclass(frozen=True)
class Variable:
    """One named variable of a factor.

    name: variable name, unique within its factor
    size: number of slots in the flat vector (1 for a categorical variable)
    unit: physical unit ("m", "rad", "1" for dimensionless, "class" for categorical)
    kind: "continuous" or "categorical"
    n_classes: class count of a categorical variable (0 for continuous)
    low, high: finite bounds where they exist, else -inf / inf
    """

    name: str
    size: int = 1
    unit: str = "1"
    kind: Kind = "continuous"
    n_classes: int = 0
    low: float = -np.inf
    high: float = np.inf

    def __post_init__(self) -> None:
        if self.size < 1:
            raise ConfigError(f"variable {self.name!r}: size must be >= 1, got {self.size}")
        if self.kind not in ("continuous", "categorical"):
            raise ConfigError(
                f"variable {self.name!r}: kind must be 'continuous' or 'categorical', got {self.kind!r}"
            )
        if self.kind == "categorical":
            if self.size != 1 or self.n_classes < 2:
                raise ConfigError(
                    f"categorical variable {self.name!r} needs size 1 and n_classes >= 2, "
                    f"got size {self.size}, n_classes {self.n_classes}"
                )
            object.__setattr__(self, "low", 0.0)
            object.__setattr__(self, "high", float(self.n_classes - 1))
        elif self.n_classes != 0:
            raise ConfigError(f"continuous variable {self.name!r} must have n_classes 0")
        if not self.low <= self.high:
            raise ConfigError(f"variable {self.name!r}: low {self.low} > high {self.high}")


@dataclass(frozen=True)
class Factor:
    """A state factor (an entity): a name and its variables, in flat order."""

    name: str
    variables: tuple[Variable, ...]

    def __post_init__(self) -> None:
        names = [v.name for v in self.variables]
        if not names:
            raise ConfigError(f"factor {self.name!r} has no variables")
        if len(set(names)) != len(names):
            raise ConfigError(f"factor {self.name!r} has duplicate variable names: {names}")

    @property
    def size(self) -> int:
        return sum(v.size for v in self.variables)

    @property
    def low(self) -> np.ndarray:
        return np.concatenate([np.full(v.size, v.low) for v in self.variables])

    @property
    def high(self) -> np.ndarray:
        return np.concatenate([np.full(v.size, v.high) for v in self.variables])

    def variable_slice(self, name: str) -> slice:
        """Slice of variable `name` inside this factor's own vector."""
        start = 0
        for v in self.variables:
            if v.name == name:
                return slice(start, start + v.size)
            start += v.size
        raise InvalidNameError(f"variable of factor {self.name!r}", name, [v.name for v in self.variables])


@dataclass(frozen=True)
class FactorSpec(FactorSizes):
    """Ordered factors plus the action's description.

    action_n: number of discrete actions (0 for a continuous action of size action_size)
    action_size: flat size of a continuous action (0 for a discrete action)
    """

    factors: tuple[Factor, ...]
    action_n: int = 0
    action_size: int = 0
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = [f.name for f in self.factors]
        if len(set(names)) != len(names):
            raise ConfigError(f"duplicate factor names: {names}")
        if (self.action_n > 0) == (self.action_size > 0):
            raise ConfigError(
                "exactly one of action_n (discrete) and action_size (continuous) must be > 0, "
                f"got action_n={self.action_n}, action_size={self.action_size}"
            )
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})

    # --- names and slices (`names`, `n_factors`, `sizes`, `flat_size`, `slices`: FactorSizes) ----
    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise InvalidNameError("factor", name, self.names) from None

    def factor(self, name: str) -> Factor:
        return self.factors[self.index(name)]

    def slice_of(self, factor: str, variable: str | None = None) -> slice:
        """Flat slice of a factor, or of one of its variables."""
        s = self.slices[self.index(factor)]
        if variable is None:
            return s
        v = self.factor(factor).variable_slice(variable)
        return slice(s.start + v.start, s.start + v.stop)

    @property
    def variable_names(self) -> tuple[str, ...]:
        """'factor.variable[k]' for every flat slot."""
        out = []
        for f in self.factors:
            for v in f.variables:
                out += (
                    [f"{f.name}.{v.name}"]
                    if v.size == 1
                    else [f"{f.name}.{v.name}[{k}]" for k in range(v.size)]
                )
        return tuple(out)

    @property
    def variable_factor_index(self) -> np.ndarray:
        """(flat_size,) factor index of each flat slot."""
        return np.concatenate([np.full(f.size, i) for i, f in enumerate(self.factors)])

    # --- observations -----------------------------------------------------------------------
    def observation_space(self, dtype: Any = np.float32):
        from gymnasium import spaces

        return spaces.Dict(
            {
                f.name: spaces.Box(f.low.astype(dtype), f.high.astype(dtype), (f.size,), dtype)
                for f in self.factors
            }
        )

    def flatten(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Dict observation (or a batch of them: leading dims kept) -> flat vector(s)."""
        missing = [n for n in self.names if n not in obs]
        if missing:
            raise InvalidNameError("factor", missing[0], list(obs))
        return np.concatenate([np.asarray(obs[n]) for n in self.names], axis=-1)

    def unflatten(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        flat = np.asarray(flat)
        if flat.shape[-1] != self.flat_size:
            raise ConfigError(f"flat vector has {flat.shape[-1]} entries, spec expects {self.flat_size}")
        return {f.name: flat[..., s].copy() for f, s in zip(self.factors, self.slices)}

    def factor_matrix(self, variable_matrix: np.ndarray, reduce: str = "any") -> np.ndarray:
        """Reduce a (..., flat_size, flat_size [+ action cols]) variable-level matrix to factor level.

        Rows are grouped by factor; columns by factor, and any trailing action columns become one column.
        reduce: "any" (boolean or) or "max".
        """
        m = np.asarray(variable_matrix)
        idx = self.variable_factor_index
        n = self.n_factors
        extra = m.shape[-1] - self.flat_size
        if m.shape[-2] != self.flat_size or extra < 0:
            raise ConfigError(f"expected (..., {self.flat_size}, >= {self.flat_size}), got {m.shape}")
        col_groups = [np.flatnonzero(idx == i) for i in range(n)]
        if extra:
            col_groups.append(np.arange(self.flat_size, m.shape[-1]))
        row_groups = [np.flatnonzero(idx == i) for i in range(n)]
        red = np.any if reduce == "any" else np.max
        rows = np.stack([red(m[..., g, :], axis=-2) for g in row_groups], axis=-2)
        return np.stack([red(rows[..., g], axis=-1) for g in col_groups], axis=-1)

    # --- serialization ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        def var(v: Variable) -> dict[str, Any]:
            return {
                "name": v.name,
                "size": v.size,
                "unit": v.unit,
                "kind": v.kind,
                "n_classes": v.n_classes,
                "low": None if not np.isfinite(v.low) else v.low,
                "high": None if not np.isfinite(v.high) else v.high,
            }

        return {
            "factors": [{"name": f.name, "variables": [var(v) for v in f.variables]} for f in self.factors],
            "action_n": self.action_n,
            "action_size": self.action_size,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FactorSpec:
        def var(v: Mapping[str, Any]) -> Variable:
            lo = -np.inf if v.get("low") is None else float(v["low"])
            hi = np.inf if v.get("high") is None else float(v["high"])
            return Variable(v["name"], int(v["size"]), v["unit"], v["kind"], int(v["n_classes"]), lo, hi)

        return cls(
            tuple(Factor(f["name"], tuple(var(v) for v in f["variables"])) for f in d["factors"]),
            action_n=int(d.get("action_n", 0)),
            action_size=int(d.get("action_size", 0)),
        )

    @classmethod
    def from_json(cls, s: str) -> FactorSpec:
        return cls.from_dict(json.loads(s))
