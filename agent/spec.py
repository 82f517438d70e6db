"""How the agent reads a factored env's description, without importing torch or the env's package.

Any object with this shape works: `elden_kitchen.factors.FactorSpec` does, and so does the plain dict
form saved in datasets (`SpecView.from_dict`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol


class VariableLike(Protocol):
    name: str
    size: int
    kind: str  # "continuous" | "categorical"
    n_classes: int


class FactorLike(Protocol):
    name: str

    @property
    def variables(self) -> Sequence[VariableLike]: ...


class FactorSpecLike(Protocol):
    @property
    def factors(self) -> Sequence[FactorLike]: ...

    action_n: int  # number of discrete actions, 0 when continuous
    action_size: int  # flat size of a continuous action, 0 when discrete


class FactorSizes:
    """Names, sizes and flat slices of an ordered `factors` sequence, derived once for every spec type
    (`SpecView` here, `elden_kitchen.factors.FactorSpec` in the product): the flat layout has one
    definition."""

    factors: Sequence[Any]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.factors)

    @property
    def n_factors(self) -> int:
        return len(self.factors)

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(f.size for f in self.factors)

    @property
    def flat_size(self) -> int:
        return sum(self.sizes)

    @property
    def slices(self) -> tuple[slice, ...]:
        """Slice of each factor in the flat vector, in factor order."""
        out, start = [], 0
        for s in self.sizes:
            out.append(slice(start, start + s))
            start += s
        return tuple(out)


@dataclass(frozen=True)
class VariableView:
    name: str
    size: int
    kind: str
    n_classes: int


@dataclass(frozen=True)
class FactorView:
    name: str
    variables: tuple[VariableView, ...]

    @property
    def size(self) -> int:
        return sum(v.size for v in self.variables)


@dataclass(frozen=True)
class SpecView(FactorSizes):
    """A read-only copy of any FactorSpecLike (or of its dict form), with derived sizes and slices."""

    factors: tuple[FactorView, ...]
    action_n: int
    action_size: int

    @classmethod
    def of(cls, spec: FactorSpecLike | Mapping[str, Any]) -> SpecView:
        if isinstance(spec, SpecView):
            return spec
        if isinstance(spec, Mapping):
            return cls.from_dict(spec)
        return cls(
            tuple(
                FactorView(
                    f.name, tuple(VariableView(v.name, v.size, v.kind, v.n_classes) for v in f.variables)
                )
                for f in spec.factors
            ),
            int(spec.action_n),
            int(spec.action_size),
        )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SpecView:
        return cls(
            tuple(
                FactorView(
                    f["name"],
                    tuple(
                        VariableView(v["name"], int(v["size"]), v["kind"], int(v.get("n_classes", 0)))
                        for v in f["variables"]
                    ),
                )
                for f in d["factors"]
            ),
            int(d.get("action_n", 0)),
            int(d.get("action_size", 0)),
        )

    @property
    def action_dim(self) -> int:
        """Width of the action input: one-hot size when discrete, else the vector size."""
        return self.action_n or self.action_size
