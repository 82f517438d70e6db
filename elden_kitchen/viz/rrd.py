"""Reading a rerun `.rrd` file back: what it holds, and the rows of one entity's component.

Used by `elden-kitchen replay` (headless summary) and by the tests, which assert on a recording's
content. Reads files that a killed process left behind too: a file without its footer, and one
that ends inside a message (the incomplete message is dropped, `Rrd.truncated` says so).
"""

from __future__ import annotations

import re
import tempfile
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, EldenKitchenError, require

_FRAME_HEADER = 16  # bytes before each message payload: kind (u64) and length (u64)
_ROW_ID = "rerun.controls.RowId"
_TRUNCATED = re.compile(r"payload \(start (\d+), length \d+\) exceeds file size")


@dataclass(frozen=True)
class Rows:
    """The temporal rows of one component of one entity, sorted by `timeline`.

    times: (R,) the timeline's values (int steps, or float seconds for a duration timeline)
    values: R batches, each a list of instances (a Transform3D translation row is [[x, y, z]])
    row_ids: R rerun row ids (they order rows logged at the same time)
    """

    times: np.ndarray
    values: list[Any]
    row_ids: list[bytes]

    def first(self) -> np.ndarray:
        """(R, ...) the first instance of each row as an array (a single-instance component)."""
        return np.array([v[0] for v in self.values])

    def __len__(self) -> int:
        return len(self.values)


class Rrd:
    """The chunks of a `.rrd` file's first recording, loaded once."""

    def __init__(self, path: str | Path):
        chunk = require("rerun.chunk", "viz", "reading a .rrd file")
        self.path = Path(path)
        if not self.path.is_file():
            raise ConfigError(f"no recording at {str(self.path)!r}; check the path")
        self.truncated = False
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": expected of an interrupted recording
            try:
                store = self._load(chunk, self.path)
            except (RuntimeError, ValueError) as e:
                m = _TRUNCATED.search(str(e))
                if m is None:
                    raise EldenKitchenError(f"cannot read {str(self.path)!r}: {e}") from e
                size = int(m.group(1)) - _FRAME_HEADER
                with tempfile.TemporaryDirectory() as tmp:
                    prefix = Path(tmp) / "prefix.rrd"
                    prefix.write_bytes(self.path.read_bytes()[:size])
                    store = self._load(chunk, prefix)
                self.truncated = True
        self.chunks = list(store.stream().to_chunks())

    def _load(self, chunk: Any, path: Path) -> Any:
        reader = chunk.RrdReader(str(path))
        store = reader.stream().collect()
        recordings = reader.recordings()
        if not recordings:
            raise EldenKitchenError(f"{str(self.path)!r} holds no recording")
        self.recordings = [r.recording_id for r in recordings]
        self.application_id = recordings[0].application_id
        self.has_blueprint = bool(reader.blueprints())
        try:
            reader.store()
            self.complete = True
        except (RuntimeError, ValueError):
            self.complete = False
        return store

    # ------------------------------------------------------------------ queries
    def entities(self) -> list[str]:
        """Every entity path (with a leading '/'), sorted; rerun's own `/__properties` left out."""
        return sorted({c.entity_path for c in self.chunks} - {"/__properties"})

    def components(self, entity: str) -> list[str]:
        """Component columns logged to `entity` ('Archetype:field'), static or temporal."""
        entity = _abs(entity)
        out: set[str] = set()
        for c in self._of(entity):
            out |= {n for n in c.to_record_batch().schema.names if ":" in n}
        return sorted(out)

    def static(self, entity: str) -> dict[str, list[Any]]:
        """{component: instances} of the static data of `entity` (empty if none)."""
        out: dict[str, list[Any]] = {}
        for c in self._of(_abs(entity)):
            if c.is_static:
                rb = c.to_record_batch()
                for n in rb.schema.names:
                    if ":" in n:
                        out[n] = rb.column(n).to_pylist()[-1]
        return out

    def rows(self, entity: str, component: str, timeline: str = "control_step") -> Rows:
        """The temporal rows of `entity` holding `component`, in the order of `timeline` (rows at
        the same time in the order they were logged)."""
        pa = require("pyarrow", "viz", "reading a .rrd file")
        found: list[tuple[float, bytes, Any]] = []
        for c in self._of(_abs(entity)):
            if c.is_static or timeline not in c.timeline_names:
                continue
            rb = c.to_record_batch()
            if component not in rb.schema.names:
                continue
            t = rb.column(timeline)
            if pa.types.is_duration(t.type):
                tv = np.asarray(t.cast(pa.int64()).to_numpy(zero_copy_only=False)) / 1e9
            else:
                tv = np.asarray(t.to_numpy(zero_copy_only=False))
            ids = rb.column(_ROW_ID).to_pylist()
            for time, row_id, v in zip(tv, ids, rb.column(component).to_pylist()):
                if v is not None:
                    found.append((time, row_id, v))
        found.sort(key=lambda r: (r[0], r[1]))
        return Rows(np.array([r[0] for r in found]), [r[2] for r in found], [r[1] for r in found])

    def latest(self, entity: str, at: float | None = None, timeline: str = "control_step") -> dict[str, Any]:
        """{component: instances} that the viewer shows for `entity` at time `at` on `timeline`
        (None: the end): static data, else each component's last row at or before `at`, unless a
        later `Clear` removed it."""
        out = self.static(entity)
        end = np.inf if at is None else at

        def last(rows: Rows) -> int | None:
            k = int(np.searchsorted(rows.times, end, side="right")) - 1
            return k if k >= 0 else None

        clears = self.rows(entity, "Clear:is_recursive", timeline)
        kc = last(clears)
        cleared = None if kc is None else (clears.times[kc], clears.row_ids[kc])
        for comp in self.components(entity):
            if comp in out or comp.startswith("Clear:"):
                continue  # static data wins over temporal data, as in the viewer
            rows = self.rows(entity, comp, timeline)
            k = last(rows)
            if k is not None and (cleared is None or (rows.times[k], rows.row_ids[k]) > cleared):
                out[comp] = rows.values[k]
        return out

    def timelines(self) -> dict[str, dict[str, float]]:
        """{timeline: {"min", "max", "rows"}} over every temporal row (durations in seconds)."""
        pa = require("pyarrow", "viz", "reading a .rrd file")
        acc: dict[str, list[np.ndarray]] = {}
        for c in self.chunks:
            if c.is_static:
                continue
            rb = c.to_record_batch()
            for name in c.timeline_names:
                t = rb.column(name)
                if pa.types.is_duration(t.type):
                    v = np.asarray(t.cast(pa.int64()).to_numpy(zero_copy_only=False)) / 1e9
                else:
                    v = np.asarray(t.to_numpy(zero_copy_only=False), np.float64)
                acc.setdefault(name, []).append(v)
        out = {}
        for name, parts in sorted(acc.items()):
            v = np.concatenate(parts)
            out[name] = {"min": float(v.min()), "max": float(v.max()), "rows": len(v)}
        return out

    def views(self) -> list[dict[str, Any]]:
        """The views of the file's blueprint (the layout the viewer opens with), each a dict:
        kind (rerun's class: "3D", "TimeSeries", "Graph", ...), name, origin, contents (queries),
        and the view's properties as {"Archetype:field": value} (e.g. "EyeControls3D:position")."""
        chunk = require("rerun.chunk", "viz", "reading a .rrd file")
        reader = chunk.RrdReader(str(self.path))
        blueprints = reader.blueprints()
        if not blueprints:
            return []
        views: dict[str, dict[str, Any]] = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chunks = list(reader.stream(store=blueprints[0]).collect().stream().to_chunks())
        for c in chunks:
            parts = c.entity_path.strip("/").split("/")
            if parts[0] != "view" or len(parts) < 2:
                continue
            v = views.setdefault(parts[1], {"properties": {}})
            rb = c.to_record_batch()
            for n in rb.schema.names:
                if ":" not in n:
                    continue
                value = rb.column(n).to_pylist()[-1]
                value = value[0] if isinstance(value, list) and len(value) == 1 else value
                if n == "ViewBlueprint:class_identifier":
                    v["kind"] = value
                elif n == "ViewBlueprint:display_name":
                    v["name"] = value
                elif n == "ViewBlueprint:space_origin":
                    v["origin"] = value
                elif n == "ViewContents:query":
                    v["contents"] = rb.column(n).to_pylist()[-1]
                elif len(parts) > 2:
                    v["properties"][n] = value
        return [v for v in views.values() if "kind" in v]

    def _of(self, entity: str) -> Iterable[Any]:
        return (c for c in self.chunks if c.entity_path == entity)

    # ------------------------------------------------------------------ summary
    def episodes(self) -> list[dict[str, Any]]:
        """One dict per finished episode, from the recorder's `/episode` markers: index, label,
        control_steps and skill_steps taken (the reset state is no step), interrupted ("" if not)."""
        fields = ("index", "label", "control_steps", "skill_steps", "interrupted")
        cols = {f: self.rows("/episode", f"Episode:{f}", "control_step").values for f in fields}
        n = len(cols["index"])
        return [{f: cols[f][k][0] if len(cols[f]) == n else None for f in fields} for k in range(n)]

    def summary(self) -> dict[str, Any]:
        """What the file holds: recordings, entities (rows, static or not, components),
        timelines (ranges), and the steps it covers: episodes, and the control and skill steps
        they took (as `elden-kitchen record` counts them; a file with no episode markers, from an
        older recorder: distinct timeline values)."""
        entities: dict[str, dict[str, Any]] = {}
        steps: dict[str, set[int]] = {"control_step": set(), "skill_step": set()}
        for c in self.chunks:
            if c.entity_path == "/__properties":
                continue
            e = entities.setdefault(c.entity_path, {"rows": 0, "static": False, "components": set()})
            rb = c.to_record_batch()
            e["components"] |= {n for n in rb.schema.names if ":" in n}
            if c.is_static:
                e["static"] = True
                continue
            e["rows"] += c.num_rows
            for name in steps:
                if name in c.timeline_names:
                    steps[name] |= set(rb.column(name).to_pylist())
        for e in entities.values():
            e["components"] = sorted(e["components"])
        episodes = self.episodes()
        if episodes:
            counts = {
                "control_steps": sum(int(e["control_steps"]) for e in episodes),
                "skill_steps": sum(int(e["skill_steps"]) for e in episodes),
                "episodes": len(episodes),
            }
        else:
            counts = {
                "control_steps": len(steps["control_step"]),
                "skill_steps": len(steps["skill_step"]),
                "episodes": len(self.rows("/state/episode", "StateChange:state", "control_step")),
            }
        return {
            "path": str(self.path),
            "bytes": self.path.stat().st_size,
            "application_id": self.application_id,
            "recordings": self.recordings,
            "blueprint": self.has_blueprint,
            "complete": self.complete,
            "truncated": self.truncated,
            "entities": dict(sorted(entities.items())),
            "timelines": self.timelines(),
            "steps": counts,
        }


def _abs(entity: str) -> str:
    return entity if entity.startswith("/") else "/" + entity


def summarize_rrd(path: str | Path) -> dict[str, Any]:
    """`Rrd(path).summary()`: entities, timelines, row counts and steps of a recording."""
    return Rrd(path).summary()


def format_summary(summary: dict[str, Any], *, max_entities: int = 40) -> str:
    """The summary as text for a terminal."""
    s = summary
    state = "complete" if s["complete"] else "no footer (interrupted run?)"
    if s["truncated"]:
        state = "truncated: the last, incomplete message was dropped"
    lines = [
        f"{s['path']}: {s['bytes'] / 1e6:.2f} MB, application {s['application_id']!r}, "
        f"recording {', '.join(s['recordings'])}, {state}",
        f"episodes {s['steps']['episodes']}, skills {s['steps']['skill_steps']}, "
        f"control steps {s['steps']['control_steps']}",
        "timelines:",
    ]
    for name, t in s["timelines"].items():
        unit = " s" if name == "sim_time" else ""
        lines.append(f"  {name:<14} {t['min']:g} .. {t['max']:g}{unit} ({t['rows']} rows)")
    ents = s["entities"]
    lines.append(f"entities ({len(ents)}):")
    for k, (name, e) in enumerate(ents.items()):
        if k == max_entities:
            lines.append(f"  ... and {len(ents) - max_entities} more")
            break
        kinds = sorted({c.split(":")[0] for c in e["components"]})
        rows = f"{e['rows']} rows" + (" + static" if e["static"] else "") if e["rows"] else "static"
        lines.append(f"  {name:<40} {rows:<18} {', '.join(kinds)}")
    return "\n".join(lines)
