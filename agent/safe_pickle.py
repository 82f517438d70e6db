"""Restricted unpickling: rebuild plain objects of trusted packages without running a file's code.

A pickle is a program: unpickling one calls whatever callables it names, so a crafted file can run
any code (`os.system`, or the constructor of a class that writes files). `loads` runs only what
rebuilding ordinary objects needs:

- it resolves a name only in a module that is already imported and belongs to a trusted package
  (`trusted`, plus numpy, gymnasium, stable_baselines3, mujoco and the stdlib containers); nothing
  is imported on the file's behalf;
- a class is instantiated the way `pickle` itself does for ordinary objects (`cls.__new__` then the
  state set on it, NEWOBJ and BUILD), never by calling it, so no constructor with side effects runs;
- the only callables a file may call (REDUCE) are value constructors: the builtin containers and
  numbers, `collections`' containers, enum lookups, and numpy's array, scalar, dtype and RNG
  reconstructors; state is never set on a class itself (no monkeypatching through BUILD);
- protocol 0/1 instantiation (INST, OBJ) is refused: `pickle.dumps` uses protocol >= 2.

Anything else raises `UnsafePickleError` naming what the file asked for. It is stdlib pickle's own
pure-Python unpickler with these checks; what `pickle.dumps` writes for objects of the trusted
packages loads unchanged (`cloudpickle`'s functions by value do not, by design).
"""

from __future__ import annotations

import enum
import io
import pickle
import sys
from collections.abc import Iterable
from typing import Any

from .errors import AgentError

_TRUSTED_ROOTS = ("numpy", "gymnasium", "stable_baselines3", "mujoco")
# Callables a pickle may call (REDUCE): they build values and do nothing else.
_CALLABLE = {
    ("builtins", n)
    for n in ("set", "frozenset", "bytearray", "bytes", "complex", "slice", "range", "list", "dict", "tuple",
              "int", "float", "str", "bool", "object")
} | {
    ("collections", "OrderedDict"), ("collections", "deque"), ("collections", "defaultdict"),
    ("_codecs", "encode"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("numpy", "dtype"), ("numpy.random._pickle", "__generator_ctor"),
    ("numpy.random._pickle", "__bit_generator_ctor"), ("numpy.random._pickle", "__randomstate_ctor"),
    ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),  # Cython: SeedSequence.__new__ + state
}  # fmt: skip
# Modules whose names resolve only to the callables above.
_EXACT_ONLY = frozenset({"builtins", "collections", "_codecs"})


class UnsafePickleError(AgentError, pickle.UnpicklingError):
    """The pickle asked for a global or a call outside what `safe_pickle.loads` allows."""


def _root(module: str) -> str:
    return module.split(".")[0]


# The pure-Python unpickler: its opcodes can be checked one by one (typeshed types it as the C one).
_PyUnpickler: Any = pickle._Unpickler  # type: ignore[attr-defined]


class _Unpickler(_PyUnpickler):
    dispatch = dict(_PyUnpickler.dispatch)

    def __init__(self, file: Any, trusted: frozenset[str]):
        super().__init__(file)
        self._trusted = trusted

    def find_class(self, module: str, name: str) -> Any:
        key = (module, name)
        if key not in _CALLABLE:
            if "." in name or module in _EXACT_ONLY or _root(module) not in self._trusted:
                raise UnsafePickleError(f"refused to load {module}.{name}: not an allowed global")
        mod = sys.modules.get(module)
        if mod is None:
            raise UnsafePickleError(f"refused to load {module}.{name}: module {module} is not imported")
        obj = getattr(mod, name, None)
        if obj is None:
            raise UnsafePickleError(f"{module}.{name} does not exist")
        if key not in _CALLABLE and not (
            isinstance(obj, type) and _root(getattr(obj, "__module__", "")) in self._trusted
        ):
            raise UnsafePickleError(f"refused to load {module}.{name}: only the package's own classes")
        return obj

    def _check_call(self, func: Any) -> None:
        key = (getattr(func, "__module__", None), getattr(func, "__qualname__", None))
        if key in _CALLABLE or func in _ALLOWED_OBJECTS:
            return
        if isinstance(func, type) and issubclass(func, enum.Enum):
            return  # Enum(value) looks a member up
        raise UnsafePickleError(f"refused to call {getattr(func, '__qualname__', func)!r} while unpickling")

    def load_reduce(self) -> None:
        self._check_call(self.stack[-2])
        super().load_reduce()

    def load_newobj(self) -> None:
        if not isinstance(self.stack[-2], type):
            raise UnsafePickleError(f"NEWOBJ of {self.stack[-2]!r}, not a class")
        super().load_newobj()

    def load_newobj_ex(self) -> None:
        if not isinstance(self.stack[-3], type):
            raise UnsafePickleError(f"NEWOBJ_EX of {self.stack[-3]!r}, not a class")
        super().load_newobj_ex()

    def load_build(self) -> None:
        if isinstance(self.stack[-2], type):
            raise UnsafePickleError(f"refused to set state on the class {self.stack[-2].__qualname__}")
        super().load_build()

    def _refuse(self) -> None:
        raise UnsafePickleError(
            "protocol 0/1 instantiation (INST/OBJ) is not allowed; pickle with protocol >= 2"
        )

    dispatch[pickle.REDUCE[0]] = load_reduce
    dispatch[pickle.NEWOBJ[0]] = load_newobj
    dispatch[pickle.NEWOBJ_EX[0]] = load_newobj_ex
    dispatch[pickle.BUILD[0]] = load_build
    dispatch[pickle.INST[0]] = _refuse
    dispatch[pickle.OBJ[0]] = _refuse


def _allowed_objects() -> set[Any]:
    """The allowed callables themselves (their __module__/__qualname__ may differ from the pickled name)."""
    out: set[Any] = set()
    for module, name in _CALLABLE:
        mod = sys.modules.get(module)
        if mod is not None and hasattr(mod, name):
            try:
                out.add(getattr(mod, name))
            except TypeError:  # unhashable
                pass
    return out


_ALLOWED_OBJECTS: set[Any] = set()


def loads(data: bytes, trusted: Iterable[str] = ()) -> Any:
    """Unpickle `data`, allowing the classes of `trusted` top-level packages (e.g. the env's package)
    besides the defaults; raises UnsafePickleError for anything else (see the module docstring)."""
    import numpy  # noqa: F401  (its reconstructors must be importable by name)

    _ALLOWED_OBJECTS.update(_allowed_objects())
    roots = frozenset(_TRUSTED_ROOTS) | {_root(t) for t in trusted}
    try:
        return _Unpickler(io.BytesIO(data), roots).load()
    except UnsafePickleError:
        raise
    except Exception as e:
        raise UnsafePickleError(f"not a loadable pickle ({type(e).__name__}: {e})") from e
