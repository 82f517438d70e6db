"""Rerun views of local dependency graphs: predicted beside ground truth, per step and over training.

A graph is a child × parent matrix, shape (n, n + 1) — factors as children, factors plus the action
(last column) as parents — or (n, n) without the action, the layout of `info["local_dependencies"]`.
Entry [i, j] is the edge parent j → child i. Self edges (i == j) are never drawn: a factor always
depends on its own past, and the ground truth leaves them False.

Entities written by `DependencyLogger` (at whatever time the target is at):

    deps/predicted, deps/ground_truth   GraphNodes (static, fixed circle layout) + directed GraphEdges
    deps/confidence                     Points2D + Arrows2D: every candidate edge coloured by its score
                                        (rerun's GraphEdges carry no colours, so this view does)
    deps/matrix                         Tensor: the child × parent score matrix (heatmap)
    deps/table                          TextDocument: the scores as a table with the factor names,
                                        edges (score >= threshold) in bold
    deps/ground_truth_matrix            Tensor: the ground-truth matrix as 0 / 1
    deps/ground_truth_table             TextDocument: the ground truth as a named table (● an edge)
    deps/errors/false_positives, deps/errors/false_negatives   Scalars, when the truth is given

Without predictions (`predictions=False`: no dynamics model) only the ground-truth entities exist.

`TrainingGraphLogger` writes graph statistics and the mean graph over training under `train/graph`;
`TrainingRecorder` is the hook that `elden-kitchen train --graph-rrd` passes to the training loop.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .recording import LogTarget, open_recording, rerun_module

_LOW = np.array([200, 200, 200, 60], np.float64)  # a score of 0: faint grey
_MID = np.array([255, 170, 0, 255], np.float64)  # at the threshold: amber
_HIGH = np.array([220, 20, 20, 255], np.float64)  # at the top of the range: red
_ACTION_COLOR = [90, 140, 255]
_FACTOR_COLOR = [120, 200, 120]


def edges_of(graph: np.ndarray, parents: Sequence[str], children: Sequence[str]) -> list[tuple[str, str]]:
    """[(parent, child), ...] of a boolean child × parent matrix, self edges left out,
    in row-major order (child by child, parents in column order)."""
    g = np.asarray(graph, bool)
    return [(parents[j], children[i]) for i, j in zip(*np.nonzero(g)) if i != j]


def confidence_colors(scores: np.ndarray, threshold: float, value_range: tuple[float, float]) -> np.ndarray:
    """(..., 4) uint8 colours: grey below the threshold fading in, amber at it, red at the top."""
    lo, hi = value_range
    s = np.asarray(scores, np.float64)[..., None]
    t_mid = np.clip((s - lo) / max(threshold - lo, 1e-12), 0, 1)
    t_top = np.clip((s - threshold) / max(hi - threshold, 1e-12), 0, 1)
    below = _LOW + (_MID - _LOW) * t_mid
    above = _MID + (_HIGH - _MID) * t_top
    return np.where(s < threshold, below, above).round().astype(np.uint8)


def _circle_layout(n: int, radius: float) -> np.ndarray:
    """(n + 1, 2) factors on a circle (first at the top, clockwise), the action at the centre."""
    a = np.pi / 2 - 2 * np.pi * np.arange(n) / n
    return np.vstack([radius * np.stack([np.cos(a), -np.sin(a)], axis=1), [[0.0, 0.0]]])


class DependencyLogger:
    """Logs, per call of `log`, a predicted dependency graph beside the ground truth.

    target: a `SceneRecorder` (logs at its current control / skill step) or a rerun stream
        (logs at whatever time was set on it)
    factor_names: the n factor names, in the order of the matrices' rows
    threshold: a score >= threshold is an edge (ELDEN: |∂ prediction / ∂ input| >= ε; an
        ensemble vote fraction: 0.5)
    value_range: (low, high) of the colour scale and the heatmap; default (0, 2 × threshold)
    predictions: whether predicted graphs will be logged; without, the predicted graph, the
        confidence view and the error series are not declared (no empty views)
    """

    def __init__(
        self,
        target: LogTarget,
        factor_names: Sequence[str],
        *,
        action_name: str = "action",
        threshold: float = 0.5,
        value_range: tuple[float, float] | None = None,
        root: str = "deps",
        predictions: bool = True,
    ):
        self.rr = rerun_module()
        self.target = target
        self.children = [str(n) for n in factor_names]
        if len(set(self.children) | {action_name}) != len(self.children) + 1:
            raise ConfigError(
                f"factor names {self.children} and action name {action_name!r} must be distinct"
            )
        if not self.children:
            raise ConfigError("factor_names is empty; give the names of the factors")
        if not np.isfinite(threshold):
            raise ConfigError(f"threshold must be finite, got {threshold}")
        self.action_name = action_name
        self.parents = [*self.children, action_name]
        self.threshold = float(threshold)
        lo, hi = (0.0, 2.0 * self.threshold) if value_range is None else map(float, value_range)
        if not (lo <= self.threshold <= hi and lo < hi):
            raise ConfigError(
                f"value_range ({lo}, {hi}) must satisfy low < high and contain the threshold {self.threshold}"
            )
        self.value_range = (lo, hi)
        self.root = root
        self.predictions = predictions
        self._pos = _circle_layout(len(self.children), radius=150.0)
        self._log_nodes()

    def _log_nodes(self) -> None:
        rr, n = self.rr, len(self.children)
        colors = [_FACTOR_COLOR] * n + [_ACTION_COLOR]
        for view in ("predicted", "ground_truth") if self.predictions else ("ground_truth",):
            self.target.log(
                f"{self.root}/{view}",
                rr.GraphNodes(node_ids=self.parents, labels=self.parents, positions=self._pos, colors=colors),
                static=True,
            )
        if not self.predictions:
            return
        self.target.log(
            f"{self.root}/confidence/nodes",
            rr.Points2D(self._pos, radii=12.0, colors=colors, labels=self.parents, show_labels=True),
            static=True,
        )
        for name in ("false_positives", "false_negatives"):
            self.target.log(
                f"{self.root}/errors/{name}", rr.SeriesLines(names=[name.replace("_", " ")]), static=True
            )

    def _matrix(self, m: Any, what: str) -> np.ndarray:
        a = np.asarray(m)
        n = len(self.children)
        if a.shape not in ((n, n + 1), (n, n)):
            raise ConfigError(
                f"{what} has shape {a.shape}; expected (n, n + 1) = ({n}, {n + 1}) child × "
                f"(parents + action), or ({n}, {n}) without the action, for factors {self.children}"
            )
        return a

    def log(
        self,
        scores: Any = None,
        *,
        predicted: Any = None,
        ground_truth: Any = None,
    ) -> dict[str, Any]:
        """Log one step: the scores' graph (scores >= threshold, or `predicted` if given), the
        ground truth, the score heatmap and the confidence view. Returns the edge lists logged
        ({"predicted": [...], "ground_truth": [...]}, (parent, child) pairs)."""
        rr = self.rr
        out: dict[str, Any] = {}
        s = None if scores is None else self._matrix(scores, "scores").astype(np.float32)
        if predicted is None and s is not None:
            predicted = s >= self.threshold
        if (predicted is not None or s is not None) and not self.predictions:
            raise ConfigError("this DependencyLogger was made with predictions=False; log ground truth only")
        if predicted is not None:
            p = self._matrix(predicted, "predicted").astype(bool)
            out["predicted"] = edges_of(p, self.parents, self.children)
            self.target.log(
                f"{self.root}/predicted",
                rr.GraphEdges(out["predicted"], graph_type=rr.GraphType.Directed),
            )
        if s is not None:
            self.target.log(
                f"{self.root}/matrix",
                rr.Tensor(s, dim_names=["child", "parent"], value_range=self.value_range),
            )
            self._log_confidence(s)
            self.target.log(f"{self.root}/table", rr.TextDocument(self.table(s), media_type="text/markdown"))
        if ground_truth is not None:
            gt = self._matrix(ground_truth, "ground_truth").astype(bool)
            out["ground_truth"] = edges_of(gt, self.parents, self.children)
            self.target.log(
                f"{self.root}/ground_truth",
                rr.GraphEdges(out["ground_truth"], graph_type=rr.GraphType.Directed),
            )
            self.target.log(
                f"{self.root}/ground_truth_matrix",
                rr.Tensor(gt.astype(np.float32), dim_names=["child", "parent"], value_range=[0, 1]),
            )
            self.target.log(
                f"{self.root}/ground_truth_table", rr.TextDocument(self.table(gt), media_type="text/markdown")
            )
            if predicted is not None:
                pred, truth = set(out["predicted"]), set(out["ground_truth"])
                self.target.log(f"{self.root}/errors/false_positives", rr.Scalars(len(pred - truth)))
                self.target.log(f"{self.root}/errors/false_negatives", rr.Scalars(len(truth - pred)))
        return out

    def table(self, m: np.ndarray) -> str:
        """A child × parent matrix as a Markdown table with the factor names: a boolean one as ●
        (edge) or blank, a score one as values with edges (>= threshold) in bold; self entries —."""
        a = np.asarray(m)
        parents = self.parents[: a.shape[1]]
        lines = ["| child ← parent | " + " | ".join(parents) + " |", "|---" * (len(parents) + 1) + "|"]
        for i, child in enumerate(self.children):
            cells = []
            for j in range(len(parents)):
                if i == j:
                    cells.append("—")
                elif a.dtype == bool:
                    cells.append("●" if a[i, j] else " ")
                else:
                    v = f"{float(a[i, j]):.2f}"
                    cells.append(f"**{v}**" if a[i, j] >= self.threshold else v)
            lines.append(f"| **{child}** | " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def _log_confidence(self, s: np.ndarray) -> None:
        n = len(self.children)
        i, j = np.nonzero(~np.eye(n, s.shape[1], dtype=bool))  # every candidate edge
        start, end = self._pos[j], self._pos[i]
        d = end - start
        length = np.linalg.norm(d, axis=1, keepdims=True)
        u = d / length
        side = np.stack([-u[:, 1], u[:, 0]], axis=1) * 4.0  # parallel lanes for a → b and b → a
        origins = start + u * 14.0 + side
        vectors = d - u * 28.0
        strong = s[i, j] >= self.threshold
        self.target.log(
            f"{self.root}/confidence/edges",
            self.rr.Arrows2D(
                origins=origins,
                vectors=vectors,
                colors=confidence_colors(s[i, j], self.threshold, self.value_range),
                radii=np.where(strong, 2.5, 1.0),
            ),
        )


def training_blueprint(root: str = "train/graph") -> Any:
    """A layout for a training `.rrd`: the graph statistics over training beside the mean graphs."""
    rrb = rerun_module().blueprint
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.TimeSeriesView(origin=f"/{root}", name="Graph statistics"),
            rrb.Vertical(
                rrb.TensorView(origin=f"/{root}/mean", name="Mean graph (latest batch)"),
                rrb.TensorView(origin=f"/{root}/mean_over_training", name="Mean graph over training"),
            ),
        ),
        collapse_panels=True,
    )


class TrainingGraphLogger:
    """Graph statistics and the mean graph over training, on their own timeline.

    Each `log(step, graphs)` takes the predicted graphs of a batch of transitions at one point in
    training, (B, n, n + 1) boolean (or (n, n + 1) already averaged), and logs under `root`:
    `mean` (Tensor: the batch's edge frequencies), `mean_over_training` (Tensor: the average of
    every batch so far, weighted by batch size), and Scalars `density` (edge fraction over the
    non-self entries) and `edges_per_sample`; with `ground_truth` of the same shape also
    `precision`, `recall`, `f1` and `accuracy` over the non-self entries. Open the stream with
    `open_recording(path, blueprint=training_blueprint())` for a matching layout.
    """

    def __init__(
        self,
        stream: Any,
        factor_names: Sequence[str],
        *,
        action_name: str = "action",
        timeline: str = "env_steps",
        root: str = "train/graph",
    ):
        self.rr = rerun_module()
        self.stream, self.timeline, self.root = stream, timeline, root
        self.children = [str(n) for n in factor_names]
        self.parents = [*self.children, action_name]
        self._sum: np.ndarray | None = None
        self._count = 0

    def _batch(self, graphs: Any, what: str) -> np.ndarray:
        g = np.asarray(graphs, np.float64)
        if g.ndim == 2:
            g = g[None]
        n = len(self.children)
        if g.ndim != 3 or g.shape[1:] not in ((n, n + 1), (n, n)):
            raise ConfigError(
                f"{what} has shape {np.shape(graphs)}; expected (B, {n}, {n + 1}) or ({n}, {n + 1})"
            )
        return g

    def log(self, step: int, graphs: Any, *, ground_truth: Any = None) -> Mapping[str, float]:
        """Log the statistics of `graphs` at `step` on the timeline; returns them."""
        rr = self.rr
        g = self._batch(graphs, "graphs")
        off = ~np.eye(g.shape[1], g.shape[2], dtype=bool)
        mean = g.mean(axis=0)
        self._sum = mean * len(g) if self._sum is None else self._sum + mean * len(g)
        self._count += len(g)
        stats = {
            "density": float(mean[off].mean()),
            "edges_per_sample": float(g[:, off].sum(axis=1).mean()),
        }
        if ground_truth is not None:
            t = self._batch(ground_truth, "ground_truth")
            if t.shape != g.shape:
                raise ConfigError(f"ground_truth shape {t.shape} differs from graphs {g.shape}")
            pb, tb = g[:, off] >= 0.5, t[:, off] >= 0.5
            tp = float((pb & tb).sum())
            precision = tp / max(float(pb.sum()), 1.0)
            recall = tp / max(float(tb.sum()), 1.0)
            stats |= {
                "precision": precision,
                "recall": recall,
                "f1": 2 * precision * recall / max(precision + recall, 1e-12),
                "accuracy": float((pb == tb).mean()),
            }
        self.stream.set_time(self.timeline, sequence=int(step))
        dims = ["child", "parent"]
        self.stream.log(f"{self.root}/mean", rr.Tensor(mean.astype(np.float32), dim_names=dims))
        self.stream.log(
            f"{self.root}/mean_over_training",
            rr.Tensor((self._sum / self._count).astype(np.float32), dim_names=dims),
        )
        for name, value in stats.items():
            self.stream.log(f"{self.root}/{name}", rr.Scalars(value))
        return stats

    @property
    def mean_over_training(self) -> np.ndarray | None:
        """(n, n + 1) edge frequency over every graph logged so far (None before the first)."""
        return None if self._sum is None else self._sum / self._count


TRAINING_METRICS = (
    "success_rate", "normalized_stage", "ext_return", "int_return", "r_int_mean", "dyn_loss",
    "graph_density", "graph_disagreement", "steps_per_s",
)  # fmt: skip


class TrainingRecorder:
    """A rollout hook for `agent.explore.train` (its `RolloutHook` protocol) writing a training `.rrd`.

    Per rollout, on the `env_steps` timeline: the run's metrics as Scalars under `train/metrics/`
    (NaN ones skipped), and once the dynamics model has started, `TrainingGraphLogger`'s graph
    statistics and mean graphs under `train/graph` (precision / recall / F1 against the envs'
    ground truth when they report one). Every log goes to disk as it happens, so an interrupted run
    leaves a readable file; `close()` writes the footer.
    """

    def __init__(
        self, path: str | Path, factor_names: Sequence[str], *, application_id: str = "elden_kitchen"
    ):
        self.path = Path(path)
        self.stream = open_recording(
            self.path, application_id=application_id, recording_id=self.path.stem,
            blueprint=training_blueprint(),
        )  # fmt: skip
        self.graphs = TrainingGraphLogger(self.stream, factor_names)
        self.rr = self.graphs.rr

    def __call__(
        self, step: int, row: Mapping[str, Any], graphs: np.ndarray | None, ground_truth: np.ndarray | None
    ) -> None:
        self.stream.set_time(self.graphs.timeline, sequence=int(step))
        for key in TRAINING_METRICS:
            value = row.get(key)
            if value is not None and np.isfinite(value):
                self.stream.log(f"train/metrics/{key}", self.rr.Scalars(float(value)))
        if graphs is not None:
            self.graphs.log(step, graphs, ground_truth=ground_truth)
        self.stream.flush()

    def close(self) -> None:
        self.stream.disconnect()
