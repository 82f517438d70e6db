"""The layering of DESIGN.md: skills/ and agent/ never import elden_kitchen; agent/spec.py imports no torch."""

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
