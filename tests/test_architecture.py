"""The layering of DESIGN.md, held: skills/ and agent/ never import elden_kitchen; agent/spec.py imports
no torch; inside elden_kitchen the order of `LAYERS` (the package docstring's); cooking, facts, task and
the entity table import no mujoco; physics imports neither cooking nor task; no module reads another
module's private names."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append(node.module)
    return out


@pytest.mark.parametrize("layer", ["skills", "agent"])
def test_generic_layers_do_not_import_the_product(layer):
    offenders = {
        str(p.relative_to(ROOT)): m
        for p in (ROOT / layer).rglob("*.py")
        for m in _imports(p)
        if m == "elden_kitchen" or m.startswith("elden_kitchen.")
    }
    assert offenders == {}, f"{layer}/ must not import elden_kitchen (use relative imports): {offenders}"


def test_agent_spec_protocol_is_torch_free():
    assert not [m for m in _imports(ROOT / "agent" / "spec.py") if m.split(".")[0] == "torch"]


def test_no_mjtenum_comparisons_against_numpy_ints():
    """mujoco >= 3.12: `model.jnt_type[i] == mjtJoint.X` is silently False; compare int() values."""
    import re

    compare = re.compile(r"(?<!int\()\b\w+\.\w+_type\[[^\]]*\]\s*(==|!=|\bin\b|\bnot in\b)")
    bad = []
    for p in list((ROOT / "elden_kitchen").rglob("*.py")) + list((ROOT / "skills").rglob("*.py")):
        for i, line in enumerate(p.read_text().splitlines(), 1):
            if compare.search(line) or re.search(r"\.qM\b", line):
                bad.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()}")
    assert bad == []


# DESIGN's order inside elden_kitchen: a module imports (at its top level) only from its own layer or
# those before it. Lazy imports inside functions are the optional boundaries (rendering, the agent).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "factors", "registration", "__init__"),
    ("entities",),  # entities and assets
    ("scene", "layout"),  # composition and layout
    ("facts", "physics"),  # physics facts
    ("cooking",),  # cooking state machines
    ("task", "appearance"),  # task predicates; the cooking state's colours
    ("sim",),  # the simulated world: physics, cooking and task composed
    ("observation", "dependencies", "counterfactual"),  # observation and ground truth
    ("kitchen_skills", "policy"),  # skill bindings and the scripted oracle
    ("envs",),
    ("viz", "recording", "rrd", "render", "dependency_views"),
    ("cli", "commands"),
)
PURE = ("entities", "facts", "cooking", "task")  # no mujoco: pure data and state machines


def _module_layer(path: Path) -> tuple[str, int]:
    rel = path.relative_to(ROOT / "elden_kitchen").with_suffix("")
    top = rel.parts[0]
    for i, layer in enumerate(LAYERS):
        if top in layer:
            return top, i
    raise AssertionError(f"elden_kitchen/{rel}: add it to a layer of LAYERS (tests/test_architecture.py)")


def _top_level_relative_imports(path: Path) -> list[str]:
    """The first elden_kitchen sub-package each top-level relative import names."""
    tree = ast.parse(path.read_text())
    depth = len(path.relative_to(ROOT / "elden_kitchen").parts) - 1  # folders below elden_kitchen
    out = []
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level:
            up = node.level - 1  # levels above the module's own package
            if up > depth:
                continue
            base = list(path.relative_to(ROOT / "elden_kitchen").parts[: depth - up])
            parts = base + (node.module.split(".") if node.module else [a.name for a in node.names][:1])
            out.append(parts[0])
    return out


def test_elden_kitchen_imports_follow_the_design_order():
    bad = []
    for p in (ROOT / "elden_kitchen").rglob("*.py"):
        name, layer = _module_layer(p)
        for target in _top_level_relative_imports(p):
            if target in ("skills", "agent", "assets"):
                continue  # the generic layers below the product
            t_layer = _module_layer(ROOT / "elden_kitchen" / f"{target}.py")[1] if target != name else layer
            if t_layer > layer:
                bad.append(f"{p.relative_to(ROOT)} imports {target} (layer {t_layer} > {layer})")
    assert bad == []


@pytest.mark.parametrize("module", PURE)
def test_pure_modules_import_no_mujoco(module):
    mods = _imports(ROOT / "elden_kitchen" / f"{module}.py")
    assert not [m for m in mods if m.split(".")[0] in ("mujoco", "dm_control", "mink")]


def test_physics_imports_neither_cooking_nor_task():
    tree = ast.parse((ROOT / "elden_kitchen" / "physics.py").read_text())
    rel = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level and n.module]
    assert not {"cooking", "task", "sim"} & {m.split(".")[0] for m in rel}


def _private_reads(path: Path) -> list[str]:
    """Reads of another module's private names: `x._name` where `_name` is not defined in this module
    (as `self._name = ...`, a `def _name` / class attribute), and `from .m import _name`."""
    tree = ast.parse(path.read_text())
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            own.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            own.add(node.target.id)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            v = node.value
            if isinstance(v, ast.Name) and v.id in ("self", "cls"):
                continue
            if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and v.func.id == "super":
                continue
            if node.attr not in own:
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.ImportFrom) and node.level:
            out += [
                f"{path.relative_to(ROOT)}:{node.lineno}: from {node.module} import {a.name}"
                for a in node.names
                if a.name.startswith("_") and not a.name.startswith("__")
            ]
    return out


@pytest.mark.parametrize("layer", ["elden_kitchen", "skills"])
def test_no_module_reads_another_modules_private_names(layer):
    """agent/ is not held to it yet: its graph code reads the model's private gather indices."""
    bad = [r for p in (ROOT / layer).rglob("*.py") for r in _private_reads(p)]
    assert bad == []
