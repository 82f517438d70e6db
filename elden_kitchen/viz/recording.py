"""Record any MuJoCo scene to a rerun `.rrd` file: geoms as primitives, moved by transforms.

Every visible geom is logged once as a rerun primitive in its body's frame (and again only where
the model changes it: colour, shape, type); per control step only the moving bodies' world poses
are recorded. Everything of an episode is kept until it ends: poses and series are then sent as columns (on the kitchen scene over ten times faster than
one `log` call per body and step), the rest as rows, and the file is flushed.
So a run killed mid-episode leaves a readable file of exactly the episodes it finished, and an
exception inside `SceneRecorder.episode()` still writes what the episode had, marked interrupted.

Entities (each MuJoCo name is one path part; unnamed elements are `body_<id>` / `geom_<id>`):

    world/<body>             Transform3D: the body's world pose, one row per recorded state (a body
                             welded to the world: at the first state and when the model moves it)
    world/<body>/<geom>      Transform3D (the geom in its body) and the primitive, when they change
    metrics/<name>           Scalars (`log_scalars`)
    state/<name>             StateConfiguration + StateChange (`log_state`)
    log/...                  TextLog (`log_text`, `next_skill`)
    camera/<name>            JPEG frames at a low rate (optional)

Timelines: `control_step` and `skill_step` (sequences) and `sim_time` (a duration [s]). All three
run on across the episodes of one file: episode k+1 starts one control step, one skill step and
one physics step after episode k ended, so episodes never overlap on any timeline.

rerun-sdk is optional (`pip install "elden-kitchen[viz]"`): it is imported when a recording opens.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np

from ..errors import ConfigError, EldenKitchenError, InvalidNameError, require

APPLICATION_ID = "elden_kitchen"
TIMELINES = ("control_step", "skill_step", "sim_time")
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)  # MuJoCo's: a material wins over it


def rerun_module(purpose: str = "recording") -> Any:
    """The `rerun` module, or MissingDependencyError with the install command."""
    return require("rerun", "viz", purpose)


def default_blueprint(
    *,
    cameras: Sequence[str] = (),
    dependencies: bool = False,
    predictions: bool = False,
    root: str = "world",
    eye: Sequence[float] | None = None,
    look_target: Sequence[float] | None = None,
) -> Any:
    """The default layout, in three columns: the 3D scene (with `eye`, `look_target`: where the
    viewer's camera starts and what it looks at [m, world frame]; None: the viewer frames everything)
    above the text log and any camera frames; the series above two state timelines (`state/**`, and
    the task stages `state/stage/**` when there are any); with `dependencies`, the ground-truth
    dependency graph above its child × parent table, and with `predictions` (a dynamics model's
    graphs were logged) the predicted graph, its score table and the confidence view beside them.
    Views of things that are not logged are left out rather than shown empty."""
    rr = rerun_module()
    rrb = rr.blueprint
    eye_controls = None
    if eye is not None and look_target is not None and np.allclose(eye, look_target):
        raise ConfigError(
            f"eye {list(eye)} and look_target {list(look_target)} coincide; the view needs a direction"
        )
    if eye is not None or look_target is not None:
        eye_controls = rrb.EyeControls3D(
            kind=rrb.components.Eye3DKind.Orbital,
            position=None if eye is None else [float(v) for v in eye],
            look_target=None if look_target is None else [float(v) for v in look_target],
            eye_up=[0.0, 0.0, 1.0],
        )
    scene = rrb.Spatial3DView(origin=f"/{root}", name="Scene", eye_controls=eye_controls)
    left: list[Any] = [scene]
    left += [rrb.Spatial2DView(origin=f"/camera/{_part(rr, c)}", name=f"Camera {c}") for c in cameras]
    left.append(rrb.TextLogView(origin="/log", name="Log"))
    middle = rrb.Vertical(
        rrb.TimeSeriesView(
            origin="/metrics",
            name="Series",
            # Head room above 1 keeps the legend off the curves (most series live in [0, 1]).
            axis_y=rrb.ScalarAxis(range=(-0.05, 1.75), zoom_lock=False),
            plot_legend=rrb.PlotLegend(corner=rrb.components.Corner2D.LeftTop, visible=True),
        ),
        rrb.StateTimelineView(origin="/state", contents=["+ /state/**", "- /state/stage/**"], name="States"),
        rrb.StateTimelineView(origin="/state/stage", name="Task stages"),
        row_shares=[5, 3, 6],
    )
    columns: list[Any] = [rrb.Vertical(*left, row_shares=[5] + [2] * len(cameras) + [2]), middle]
    shares = [5, 4]
    if dependencies:
        truth = rrb.Vertical(
            rrb.GraphView(origin="/deps/ground_truth", name="Ground-truth dependencies"),
            rrb.TextDocumentView(origin="/deps/ground_truth_table", name="Ground truth: child × parent"),
            row_shares=[3, 2],
        )
        if predictions:
            columns.append(
                rrb.Vertical(
                    rrb.Horizontal(
                        rrb.GraphView(origin="/deps/predicted", name="Predicted dependencies"),
                        rrb.GraphView(origin="/deps/ground_truth", name="Ground-truth dependencies"),
                    ),
                    rrb.Tabs(
                        rrb.TextDocumentView(origin="/deps/table", name="Scores: child × parent"),
                        rrb.TextDocumentView(
                            origin="/deps/ground_truth_table", name="Ground truth: child × parent"
                        ),
                        rrb.Spatial2DView(origin="/deps/confidence", name="Confidence"),
                        rrb.TensorView(origin="/deps/matrix", name="Score heatmap"),
                    ),
                    rrb.TimeSeriesView(origin="/deps/errors", name="Edge errors vs ground truth"),
                    row_shares=[3, 3, 1],
                )
            )
            shares = [4, 3, 4]
        else:
            columns.append(truth)
            shares = [9, 7, 7]
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=shares),
        collapse_panels=True,
    )


def open_recording(
    path: str | Path,
    *,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
    blueprint: Any = None,
) -> Any:
    """A `rerun.RecordingStream` writing to `path` (headless: no viewer, no network).

    Wall-clock `log_time` and `log_tick` are off, so files depend only on what was logged.
    `blueprint` defaults to `default_blueprint()`. Close it with `stream.disconnect()` (or let it
    be garbage collected) to write the file's footer; a file without one is still readable.
    """
    rr = rerun_module()
    path = Path(path)
    if path.suffix != ".rrd":
        raise ConfigError(f"recording path {str(path)!r} must end in .rrd, e.g. episodes.rrd")
    if not path.parent.exists():
        raise ConfigError(f"folder {str(path.parent)!r} of the recording does not exist; create it")
    stream = rr.RecordingStream(application_id, recording_id=recording_id)
    stream.save(str(path), default_blueprint=default_blueprint() if blueprint is None else blueprint)
    stream.set_log_time_enabled(False)
    stream.set_log_tick_enabled(False)
    return stream


class LogTarget(Protocol):
    """Anything with `RecordingStream.log`'s shape: a stream or a `SceneRecorder`."""

    def log(self, entity_path: str, *archetypes: Any, static: bool = False) -> None: ...


@dataclass(frozen=True)
class RecorderConfig:
    """What a `SceneRecorder` logs.

    root: entity path under which the scene goes
    geom_groups: geom groups that are drawn (MuJoCo's viewer shows 0, 1, 2; collision geoms
        conventionally live in group 3); geoms with alpha 0 at construction are never drawn
    plane_extent: half size [m] of a plane whose size is 0 (infinite in MuJoCo), when nothing
        else is drawn to size it by
    plane_margin: a plane is drawn only as far as the rest of the scene reaches (at the first
        recorded state) plus this margin [m]: MuJoCo floors are often far larger than the scene,
        and a huge slab pushes the viewer's camera back until the scene is a speck
    plane_thickness: thickness [m] of the flat box that stands for a plane (its top at z = 0)
    track_colors: re-colour a geom at the step its effective colour (`geom_rgba`, or its
        material's) changes, so glowing burners and browning food show in the replay
    cameras: MuJoCo camera names whose frames are recorded (rendered with mujoco.Renderer)
    camera_period: simulated time [s] between two recorded frames of each camera
    camera_size: (height, width) [px] of a frame; within the model's offscreen buffer
    jpeg_quality: JPEG quality of recorded frames, 1..100
    """

    root: str = "world"
    geom_groups: tuple[int, ...] = (0, 1, 2)
    plane_extent: float = 2.0
    plane_margin: float = 0.3
    plane_thickness: float = 0.002
    track_colors: bool = True
    cameras: tuple[str, ...] = ()
    camera_period: float = 0.5
    camera_size: tuple[int, int] = (240, 320)
    jpeg_quality: int = 80

    def __post_init__(self) -> None:
        if not self.root or self.root.startswith("/") or self.root.endswith("/"):
            raise ConfigError(f"root {self.root!r} must be a relative entity path such as 'world'")
        if any(not 0 <= g <= 5 for g in self.geom_groups):
            raise ConfigError(f"geom_groups {self.geom_groups} must be MuJoCo groups 0..5")
        if not (self.plane_extent > 0 and self.plane_thickness > 0 and self.plane_margin >= 0):
            raise ConfigError(
                f"plane_extent {self.plane_extent} and plane_thickness {self.plane_thickness} must be > 0 [m], "
                f"plane_margin {self.plane_margin} >= 0 [m]"
            )
        if not self.camera_period > 0:
            raise ConfigError(f"camera_period must be > 0 [s], got {self.camera_period}")
        if len(self.camera_size) != 2 or min(self.camera_size) < 1:
            raise ConfigError(f"camera_size must be (height, width) >= 1 px, got {self.camera_size}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")


def _part(rr: Any, name: str) -> str:
    return str(rr.escape_entity_path_part(name))


def _u8(rgba: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.asarray(rgba, np.float64) * 255.0), 0, 255).astype(np.uint8)


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def _vertex_normals(vert: np.ndarray, face: np.ndarray) -> np.ndarray:
    """(V, 3) area-weighted vertex normals, so meshes shade smoothly."""
    n = np.cross(vert[face[:, 1]] - vert[face[:, 0]], vert[face[:, 2]] - vert[face[:, 0]])
    out = np.zeros_like(vert)
    for k in range(3):
        np.add.at(out, face[:, k], n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(norm > 0, norm, 1.0)


def _texture_means(m: mujoco.MjModel) -> np.ndarray:
    """(nmat, 3) the mean colour in [0, 1] of each material's RGB texture (ones without one)."""
    out = np.ones((m.nmat, 3), np.float32)
    role = int(mujoco.mjtTextureRole.mjTEXROLE_RGB)
    for k in range(m.nmat):
        t = int(m.mat_texid[k, role])
        if t < 0 or int(m.tex_nchannel[t]) < 3:
            continue
        n, c = int(m.tex_height[t] * m.tex_width[t]), int(m.tex_nchannel[t])
        texels = np.asarray(m.tex_data[m.tex_adr[t] : m.tex_adr[t] + n * c]).reshape(n, c)
        out[k] = texels[:, :3].mean(axis=0) / 255.0
    return out


_SUPPORTED = {
    int(mujoco.mjtGeom.mjGEOM_PLANE),
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_MESH),
}


@dataclass
class _Episode:
    """Everything buffered until the episode ends."""

    index: int
    label: str = ""
    skills: int = 0  # `next_skill` calls
    rows: list[tuple[int, int, float]] = field(default_factory=list)  # per recorded state
    xpos: list[np.ndarray] = field(default_factory=list)  # (B, 3) each
    xquat: list[np.ndarray] = field(default_factory=list)  # (B, 4) wxyz each
    scalars: dict[str, tuple[list[tuple[int, int, float]], list[float]]] = field(default_factory=dict)
    deferred: list[tuple[tuple[int, int, float], str, tuple]] = field(default_factory=list)  # rows


class SceneRecorder:
    """Records a MuJoCo scene, episode by episode, into a rerun stream.

    Usage, for any model (`step` once per control step, after the physics substeps):

        stream = open_recording("episodes.rrd")
        rec = SceneRecorder(model, stream)
        with rec.episode(data, label="seed 0"):   # records the reset state
            for skill in skills:
                rec.next_skill(f"MOVE_TO {skill}")
                for _ in range(n_control_steps):
                    ...; mujoco.mj_step(model, data, nstep=n_substeps); rec.step(data)
                    rec.log_scalars({"melt": melt})
                rec.log_state("stove", "on" if stove_on else "off")
        stream.disconnect()

    Each recorded state is one row of every moving body's transform: the reset state plus one row
    per `step`. Poses are MuJoCo's `data.xpos` / `data.xquat` as they are when `step` is called.
    The geoms (shape, colour, pose in their body) and the poses of bodies welded to the world are
    logged at the first recorded state and again at any state where the model says they changed,
    so run-time model edits (a fixture moved by a layout, a glowing burner, butter that melts into
    a puddle of another geom type) show in the replay. `log(entity, archetype)` logs anything else
    at the current time (the dependency views use it).
    """

    def __init__(self, model: mujoco.MjModel, stream: Any, config: RecorderConfig | None = None):
        self.rr = rerun_module()
        self.model, self.stream = model, stream
        self.config = config = RecorderConfig() if config is None else config
        cams = [model.camera(i).name for i in range(model.ncam)]
        for c in config.cameras:
            if c not in cams:
                raise InvalidNameError("camera", c, cams)
        h, w = config.camera_size
        if config.cameras and (w > model.vis.global_.offwidth or h > model.vis.global_.offheight):
            raise ConfigError(
                f"camera_size {config.camera_size} exceeds the model's offscreen buffer "
                f"({model.vis.global_.offheight}, {model.vis.global_.offwidth}); lower it or raise "
                '<visual><global offwidth="..." offheight="..."/> in the model'
            )
        rr, m = self.rr, model
        self.body_entities = {
            b: f"{config.root}/{_part(rr, m.body(b).name or f'body_{b}')}" for b in range(m.nbody)
        }
        self._texture_rgb = _texture_means(m)  # (nmat, 3): rerun draws no textures, so their mean colour
        rgba = self._effective_rgba(np.arange(m.ngeom))
        groups = set(config.geom_groups)
        self.geom_entities: dict[int, str] = {}
        self.skipped_geoms: list[str] = []  # visible geoms with no rerun primitive (hfield, sdf)
        for g in range(m.ngeom):
            if int(m.geom_group[g]) not in groups or rgba[g, 3] <= 0:
                continue
            name = m.geom(g).name or f"geom_{g}"
            if int(m.geom_type[g]) not in _SUPPORTED:
                self.skipped_geoms.append(name)
                continue
            self.geom_entities[g] = f"{self.body_entities[int(m.geom_bodyid[g])]}/{_part(rr, name)}"
        self._geoms = np.array(sorted(self.geom_entities), dtype=int)  # (G,) drawn geoms
        drawn = np.unique(m.geom_bodyid[self._geoms]).astype(int)
        # A body moves iff it is not welded to the world (mocap bodies are their own weld root);
        # only bodies with drawn geoms get an entity (dm_control's attachment frames have none).
        self.moving_bodies = drawn[m.body_weldid[drawn] != 0]
        self.fixed_bodies = drawn[m.body_weldid[drawn] == 0]
        self._control_step, self._skill_step, self._sim_time = 0, 0, 0.0
        self._next_start = (0, 0, 0.0)
        self._sim_offset = 0.0  # sim_time - data.time in the current episode [s]
        self._episode: _Episode | None = None
        self._n_episodes = 0
        self._states: dict[str, str] = {}
        self._series: set[str] = set()
        self._renderer: Any = None
        self._next_frame: dict[str, float] = {}
        # What the file shows of the model, to log only changes: raw bytes for a cheap test,
        # then per-geom copies to find which geoms changed.
        self._seen_shape, self._seen_color, self._seen_fixed = b"", b"", b""
        self._shape: tuple[np.ndarray, ...] | None = None
        self._color: np.ndarray | None = None  # (G, 4) uint8 as logged
        self._kind: dict[int, Any] = {}  # geom -> archetype class logged for it
        self.stream.log(config.root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # ------------------------------------------------------------------ the scene
    def _primitive(self, g: int, rgba: np.ndarray, data: mujoco.MjData) -> Any:
        """The rerun archetype of geom `g` in its own frame, coloured `rgba` (uint8)."""
        rr, m, cfg = self.rr, self.model, self.config
        t, s = int(m.geom_type[g]), m.geom_size[g]
        kw = {"colors": [rgba], "fill_mode": rr.components.FillMode.Solid}  # rerun's default: wireframe
        G = mujoco.mjtGeom
        if t == int(G.mjGEOM_BOX):
            return rr.Boxes3D(half_sizes=[s], **kw)
        if t == int(G.mjGEOM_SPHERE):
            return rr.Ellipsoids3D(half_sizes=[[s[0]] * 3], **kw)
        if t == int(G.mjGEOM_ELLIPSOID):
            return rr.Ellipsoids3D(half_sizes=[s], **kw)
        if t == int(G.mjGEOM_CAPSULE):
            # rerun's capsule starts at its origin and runs along +z; MuJoCo's is centred.
            return rr.Capsules3D(lengths=[2 * s[1]], radii=[s[0]], translations=[[0, 0, -s[1]]], **kw)
        if t == int(G.mjGEOM_CYLINDER):
            return rr.Cylinders3D(lengths=[2 * s[1]], radii=[s[0]], centers=[[0, 0, 0]], **kw)
        if t == int(G.mjGEOM_PLANE):
            reach = self._reach_in_plane(g, data)
            hx, hy = (min(v if v > 0 else np.inf, reach) for v in s[:2])
            hx, hy = (v if np.isfinite(v) else cfg.plane_extent for v in (hx, hy))
            ht = cfg.plane_thickness / 2
            return rr.Boxes3D(half_sizes=[[hx, hy, ht]], centers=[[0, 0, -ht]], **kw)
        if t == int(G.mjGEOM_MESH):
            mid = int(m.geom_dataid[g])
            va, vn = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            fa, fn = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
            vert = np.asarray(m.mesh_vert[va : va + vn], np.float32)
            face = np.asarray(m.mesh_face[fa : fa + fn], np.uint32)
            normals = _vertex_normals(vert, face)
            return rr.Mesh3D(
                vertex_positions=vert, triangle_indices=face, vertex_normals=normals, albedo_factor=rgba
            )
        return None

    def _reach_in_plane(self, plane: int, data: mujoco.MjData) -> float:
        """How far [m] the other drawn geoms reach from the plane's origin along its x and y axes
        (their bounding boxes), plus the margin; inf when nothing else is drawn."""
        m = self.model
        others = np.array([g for g in self._geoms if int(m.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE)])
        if len(others) == 0:
            return np.inf
        rp = data.geom_xmat[plane].reshape(3, 3)
        rg = data.geom_xmat[others].reshape(-1, 3, 3)  # (n, 3, 3)
        center, half = m.geom_aabb[others, :3], m.geom_aabb[others, 3:]  # in each geom's frame
        world = data.geom_xpos[others] + np.einsum("nij,nj->ni", rg, center)
        local = (world - data.geom_xpos[plane]) @ rp  # (n, 3) box centres in the plane's frame
        rel = np.abs(np.einsum("ji,njk->nik", rp, rg))  # |R_plane^T R_geom|
        extent = np.abs(local[:, :2]) + np.einsum("nij,nj->ni", rel, half)[:, :2]
        return float(extent.max() + self.config.plane_margin)

    def _effective_rgba(self, geoms: np.ndarray | None = None) -> np.ndarray:
        """(G, 4) the colour MuJoCo draws: geom_rgba unless it is the default and a material is set."""
        m = self.model
        g = self._geoms if geoms is None else geoms
        rgba = np.array(m.geom_rgba[g], np.float32)
        mat = m.geom_matid[g]
        use_mat = (mat >= 0) & np.all(rgba == _DEFAULT_RGBA, axis=1)
        if use_mat.any():
            rgba[use_mat] = m.mat_rgba[mat[use_mat]]
            rgba[use_mat, :3] *= self._texture_rgb[mat[use_mat]]
        return rgba

    def _log_scene_changes(self, data: mujoco.MjData) -> None:
        """Log the geoms and fixed bodies the model changed since the last recorded state."""
        m, rr, g = self.model, self.rr, self._geoms
        fields = (m.geom_type, m.geom_dataid, m.geom_size, m.geom_pos, m.geom_quat)
        raw = b"".join(a.tobytes() for a in fields)
        reshaped: set[int] = set()
        if raw != self._seen_shape:
            self._seen_shape = raw
            shape = tuple(np.array(a[g]) for a in fields)
            if self._shape is None:
                changed = np.ones(len(g), bool)
            else:
                changed = np.zeros(len(g), bool)
                for new, old in zip(shape, self._shape):
                    changed |= (new != old).reshape(len(g), -1).any(axis=1)
            self._shape = shape
            reshaped = {int(i) for i in np.flatnonzero(changed)}
        raw = m.geom_rgba.tobytes() + m.mat_rgba.tobytes()
        recolored: set[int] = set()
        if self._color is None or (self.config.track_colors and raw != self._seen_color):
            self._seen_color = raw
            rgba = _u8(self._effective_rgba())  # (G, 4)
            changed = np.ones(len(g), bool) if self._color is None else (rgba != self._color).any(axis=1)
            self._color = rgba
            recolored = {int(i) for i in np.flatnonzero(changed)}
        colors = self._color
        for i in sorted(reshaped | recolored):
            geom, entity = int(g[i]), self.geom_entities[int(g[i])]
            color = colors[i]
            if i in reshaped:
                arch = self._primitive(geom, color, data)
                if geom in self._kind and (arch is None or type(arch) is not self._kind[geom]):
                    self.log(entity, rr.Clear(recursive=False))  # the old primitive's components
                if arch is None:  # changed to a type rerun cannot draw
                    self._kind.pop(geom, None)
                    continue
                self._kind[geom] = type(arch)
                local = rr.Transform3D(translation=m.geom_pos[geom], quaternion=_xyzw(m.geom_quat[geom]))
                self.log(entity, local, arch)
            elif geom in self._kind:
                kind = self._kind[geom]
                value = {"albedo_factor": color} if kind is rr.Mesh3D else {"colors": [color]}
                self.log(entity, kind.from_fields(**value))
        raw = m.body_pos.tobytes() + m.body_quat.tobytes()
        if raw != self._seen_fixed:
            self._seen_fixed = raw
            for b in self.fixed_bodies:
                pose = rr.Transform3D(translation=data.xpos[b], quaternion=_xyzw(data.xquat[b]))
                self.log(self.body_entities[int(b)], pose)

    # ------------------------------------------------------------------ time
    @property
    def time(self) -> dict[str, float]:
        """The current time on each timeline (sim_time in seconds)."""
        return {
            "control_step": self._control_step,
            "skill_step": self._skill_step,
            "sim_time": self._sim_time,
        }

    @property
    def n_episodes(self) -> int:
        """Episodes begun so far."""
        return self._n_episodes

    def _set_time(self, control_step: int, skill_step: int, sim_time: float) -> None:
        self.stream.set_time("control_step", sequence=control_step)
        self.stream.set_time("skill_step", sequence=skill_step)
        self.stream.set_time("sim_time", duration=sim_time)

    def log(self, entity_path: str, *archetypes: Any, static: bool = False) -> None:
        """`RecordingStream.log` at the current time (the recorder's three timelines).

        Inside an episode the row is kept until the episode ends, like everything else of it.
        """
        if static:
            self.stream.log(entity_path, *archetypes, static=True)
        elif self._episode is not None:
            now = (self._control_step, self._skill_step, self._sim_time)
            self._episode.deferred.append((now, entity_path, archetypes))
        else:
            self._set_time(self._control_step, self._skill_step, self._sim_time)
            self.stream.log(entity_path, *archetypes)

    # ------------------------------------------------------------------ episodes
    @contextlib.contextmanager
    def episode(self, data: mujoco.MjData, *, label: str | None = None) -> Iterator[SceneRecorder]:
        """`begin_episode`, then `end_episode` on exit; on an exception, what was recorded of
        the episode is still written (marked interrupted) and the exception propagates."""
        self.begin_episode(data, label=label)
        try:
            yield self
        except BaseException as e:
            self.end_episode(interrupted=f"{type(e).__name__}: {e}".rstrip(": "))
            raise
        self.end_episode()

    def begin_episode(self, data: mujoco.MjData, *, label: str | None = None) -> None:
        """Start an episode at `data`'s (reset) state, which becomes its first recorded state."""
        if self._episode is not None:
            raise EldenKitchenError("begin_episode called inside an episode; call end_episode first")
        self._control_step, self._skill_step, start_time = self._next_start
        self._sim_offset = start_time - float(data.time)
        self._episode = _Episode(index=self._n_episodes)
        self._n_episodes += 1
        self._states.clear()
        self._next_frame = dict.fromkeys(self.config.cameras, -math.inf)
        self._record(data)
        text = f"episode {self._episode.index} begins" + (f": {label}" if label else "")
        self.log_text(text, entity="log/episode")
        self._episode.label = label or ""

    def step(self, data: mujoco.MjData) -> None:
        """Record the state after one control step."""
        if self._episode is None:
            raise EldenKitchenError("step called outside an episode; call begin_episode first")
        self._control_step += 1
        self._record(data)

    def next_skill(self, label: str | None = None) -> int:
        """Advance the skill step (the control steps that follow belong to it); log `label`."""
        if self._episode is None:
            raise EldenKitchenError("next_skill called outside an episode; call begin_episode first")
        self._skill_step += 1
        self._episode.skills += 1
        if label is not None:
            self.log_text(label, entity="log/skill")
        return self._skill_step

    def _record(self, data: mujoco.MjData) -> None:
        ep = self._episode
        assert ep is not None  # callers checked
        self._sim_time = self._sim_offset + float(data.time)
        ep.rows.append((self._control_step, self._skill_step, self._sim_time))
        ep.xpos.append(data.xpos[self.moving_bodies])
        ep.xquat.append(data.xquat[self.moving_bodies])
        self._log_scene_changes(data)
        for cam, due in self._next_frame.items():
            if self._sim_time >= due:
                self._log_frame(cam, data)
                self._next_frame[cam] = self._sim_time + self.config.camera_period - 1e-9

    def _log_frame(self, camera: str, data: mujoco.MjData) -> None:
        if self._renderer is None:
            h, w = self.config.camera_size
            self._renderer = mujoco.Renderer(self.model, height=h, width=w)
        self._renderer.update_scene(data, camera=camera)
        rgb = self._renderer.render()
        self.log(
            f"camera/{_part(self.rr, camera)}",
            self.rr.Image(rgb).compress(jpeg_quality=self.config.jpeg_quality),
        )

    def end_episode(self, *, interrupted: str | None = None) -> None:
        """Send the episode's buffered poses and series as columns, then flush the file."""
        ep = self._episode
        if ep is None:
            raise EldenKitchenError("end_episode called outside an episode")
        rr = self.rr
        if interrupted is not None:
            self.log_text(
                f"episode {ep.index} interrupted: {interrupted}", entity="log/episode", level="WARN"
            )
        rows = np.array([r[:2] for r in ep.rows], np.int64)  # (T, 2)
        times = np.array([r[2] for r in ep.rows], np.float64)
        index = self._time_columns(rows, times)
        pos = np.stack(ep.xpos).astype(np.float32)  # (T, B, 3)
        quat = _xyzw(np.stack(ep.xquat)).astype(np.float32)  # (T, B, 4)
        for k, b in enumerate(self.moving_bodies):
            self.stream.send_columns(
                self.body_entities[int(b)],
                indexes=index,
                columns=rr.Transform3D.columns(translation=pos[:, k], quaternion=quat[:, k]),
            )
        for name, (srows, values) in ep.scalars.items():
            sr = np.array([r[:2] for r in srows], np.int64)
            st = np.array([r[2] for r in srows], np.float64)
            self.stream.send_columns(
                f"metrics/{name}",
                indexes=self._time_columns(sr, st),
                columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)),
            )
        last = None
        for now, entity, archetypes in ep.deferred:
            if now != last:
                self._set_time(*now)
                last = now
            self.stream.log(entity, *archetypes)
        last_c, last_s, last_t = ep.rows[-1]
        self._next_start = (last_c + 1, last_s + 1, last_t + float(self.model.opt.timestep))
        # The episode's end, one step after its last state (where the next episode would begin):
        # the final states are held to here, so a change at the last step (a stove switched off,
        # the last stage done) has a width in the viewer's state timelines, even at the file's end.
        self._set_time(*self._next_start)
        for name, value in self._states.items():
            self.stream.log(f"state/{name}", rr.StateChange(state=value))
        self.stream.log(
            "episode",
            rr.DynamicArchetype(
                "Episode",
                components={
                    "index": [ep.index],
                    "label": [ep.label],
                    "control_steps": [len(ep.rows) - 1],
                    "skill_steps": [ep.skills],
                    "interrupted": [interrupted or ""],
                },
            ),
        )
        self.stream.flush()
        self._episode = None

    def _time_columns(self, steps: np.ndarray, times: np.ndarray) -> list[Any]:
        rr = self.rr
        return [
            rr.TimeColumn("control_step", sequence=steps[:, 0]),
            rr.TimeColumn("skill_step", sequence=steps[:, 1]),
            rr.TimeColumn("sim_time", duration=times),
        ]

    # ------------------------------------------------------------------ series, states, text
    def declare_series(
        self, name: str, color: Sequence[float] | None = None, label: str | None = None
    ) -> None:
        """Name series `metrics/<name>` in the legend (`label`, default its last path part) and fix
        its RGBA colour in [0, 1] (default: the viewer picks one). Optional: `log_scalars` declares
        an undeclared series with the defaults."""
        self._series.add(name)
        kw: dict[str, Any] = {"names": [label or name.split("/")[-1]]}
        if color is not None:
            kw["colors"] = [_u8(np.asarray(color, np.float64))]
        self.stream.log(f"metrics/{name}", self.rr.SeriesLines(**kw), static=True)

    def label_body(self, body: str | int, text: str, offset: Sequence[float] = (0.0, 0.0, 0.05)) -> None:
        """Show `text` next to a body in the 3D view (it moves with the body); `offset` [m] in the
        body's frame."""
        m = self.model
        b = body if isinstance(body, int) else mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if not 0 <= b < m.nbody:
            raise InvalidNameError("body", str(body), [m.body(i).name for i in range(m.nbody)])
        self.stream.log(
            f"{self.body_entities[b]}/label",
            self.rr.Points3D(
                [offset], radii=0.004, labels=[text], show_labels=True, colors=[[255, 255, 255]]
            ),
            static=True,
        )

    def log_scalars(self, values: Mapping[str, float]) -> None:
        """Buffer one value per series (`metrics/<name>`; a '/' in a name nests it) at the current time."""
        ep = self._episode
        if ep is None:
            raise EldenKitchenError("log_scalars called outside an episode; call begin_episode first")
        now = (self._control_step, self._skill_step, self._sim_time)
        for name, value in values.items():
            if name not in self._series:
                self.declare_series(name)
            srows, vals = ep.scalars.setdefault(name, ([], []))
            srows.append(now)
            vals.append(float(value))

    def declare_state(
        self,
        name: str,
        values: Sequence[str],
        colors: Sequence[Sequence[float]] | None = None,
    ) -> None:
        """Name the values a state timeline takes, with RGBA colours in [0, 1] (optional)."""
        kw: dict[str, Any] = {"values": list(values)}
        if colors is not None:
            if len(colors) != len(values):
                raise ConfigError(
                    f"state {name!r}: {len(colors)} colours for {len(values)} values; give one each"
                )
            kw["colors"] = [_u8(np.asarray(c, np.float64)) for c in colors]
        self.stream.log(f"state/{name}", self.rr.StateConfiguration(**kw), static=True)

    def log_state(self, name: str, value: str) -> None:
        """Set state `name` to `value`; only changes are logged (and each episode's first value)."""
        value = str(value)
        if self._states.get(name) != value:
            self._states[name] = value
            self.log(f"state/{name}", self.rr.StateChange(state=value))

    def log_text(self, text: str, *, level: str = "INFO", entity: str = "log") -> None:
        """A line in the text log at the current time (level: TRACE, DEBUG, INFO, WARN, ERROR)."""
        self.log(entity, self.rr.TextLog(text, level=level))

    def close(self) -> None:
        """Release the renderer (if frames were recorded)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


# ---------------------------------------------------------------------- recording an env
STAGE_VALUES = ("pending", "done")
STAGE_COLORS = ((0.42, 0.42, 0.45, 1.0), (0.2, 0.75, 0.3, 1.0))  # grey, green
REWARD_COLOR = (0.95, 0.95, 0.95, 1.0)  # white: the sparse reward spikes at success
STAGE_COLOR = (0.25, 0.6, 1.0, 1.0)  # blue


class Policy(Protocol):
    def reset(self) -> None: ...

    def __call__(self, obs: Any) -> Any: ...


@dataclass(frozen=True)
class EpisodeRecord:
    """What `record_episodes` saw of one episode."""

    index: int
    seed: int | None
    skill_steps: int
    control_steps: int
    total_reward: float
    terminated: bool
    truncated: bool
    info: dict = field(repr=False)


def record_episodes(
    env: Any,
    policy: Policy,
    recorder: SceneRecorder,
    *,
    episodes: int,
    seed: int | None = 0,
    max_skill_steps: int | None = None,
    action_label: Callable[[Any], str] = str,
    on_control_step: Callable[[SceneRecorder], None] | None = None,
    on_skill_step: Callable[[SceneRecorder, Any, Any, float, dict], None] | None = None,
    outcome_key: str = "skill_result",
    skill_text: Callable[[Any, dict], tuple[str, str]] | None = None,
    dependencies: Any = None,
    scorer: Callable[[Any, Any, Any], Any] | None = None,
) -> list[EpisodeRecord]:
    """Run `policy` in a Gymnasium MuJoCo env for `episodes` episodes and record them.

    The env's unwrapped object must expose `model` and `data`. If it also has
    `control_callbacks` (a list of zero-argument callables it calls after every control step),
    every control step is recorded; otherwise one state per `env.step`. Per skill step the
    recorder logs the action as one text line at the skill's step (`log/skill`: "skill k: TEXT",
    k counting from 1 in each episode, so in the first episode k is the `skill_step`; TEXT is
    `skill_text(action, info)`'s (text, level), by default "LABEL → OUTCOME" with
    `action_label(action)`, called before the step, and `info[outcome_key]`), the reward
    (`metrics/reward`) and, when the env reports them, `info["normalized_stage"]`
    (`metrics/normalized_stage`) and `info["stages"]` (state timelines `state/stage/<k>_<name>`,
    k = 1, 2, ... in the env's order: pending / done). With `dependencies` (a
    `DependencyLogger`) it logs `scorer(obs, action, next_obs)` (a child × parent score matrix;
    None: no prediction) beside `info["local_dependencies"]`. `on_control_step(recorder)` and
    `on_skill_step(recorder, action, obs, reward, info)` add env-specific series and states.
    Episode k is reset with `seed + k` (None: unseeded).
    """
    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes}")
    base = env.unwrapped
    for attr in ("model", "data"):
        if not hasattr(base, attr):
            raise ConfigError(f"env {type(base).__name__} has no `{attr}`; record needs a MuJoCo env")
    callbacks = getattr(base, "control_callbacks", None)
    out: list[EpisodeRecord] = []
    n_control = 0
    stages_declared: set[str] = set()
    stage_series = False
    recorder.declare_series("reward", REWARD_COLOR)

    def on_control() -> None:
        nonlocal n_control
        n_control += 1
        recorder.step(base.data)
        if on_control_step is not None:
            on_control_step(recorder)

    for k in range(episodes):
        ep_seed = None if seed is None else seed + k
        obs, info = env.reset(seed=ep_seed)
        policy.reset()
        n_control, total, skills = 0, 0.0, 0
        terminated = truncated = False
        if callbacks is not None:
            callbacks.append(on_control)
        try:
            with recorder.episode(base.data, label=f"seed {ep_seed}"):
                while not (terminated or truncated):
                    if max_skill_steps is not None and skills >= max_skill_steps:
                        break
                    action = policy(obs)
                    label = action_label(action)
                    recorder.next_skill()
                    skills += 1
                    prev = obs
                    try:
                        obs, reward, terminated, truncated, info = env.step(action)
                    except BaseException as e:
                        recorder.log_text(
                            f"skill {skills}: {label} → raised {type(e).__name__}", entity="log/skill",
                            level="ERROR",
                        )  # fmt: skip
                        raise
                    if callbacks is None:
                        on_control()
                    total += float(reward)
                    if "normalized_stage" in info and not stage_series:
                        stage_series = True
                        recorder.declare_series("normalized_stage", STAGE_COLOR, "normalized stage")
                    scalars = {"reward": float(reward)}
                    if "normalized_stage" in info:
                        scalars["normalized_stage"] = float(info["normalized_stage"])
                    recorder.log_scalars(scalars)
                    for k_stage, (stage, done) in enumerate(info.get("stages", {}).items(), start=1):
                        lane = f"stage/{k_stage}_{stage}"  # numbered: the viewer sorts lanes by name
                        if lane not in stages_declared:
                            stages_declared.add(lane)
                            recorder.declare_state(lane, STAGE_VALUES, STAGE_COLORS)
                        recorder.log_state(lane, STAGE_VALUES[bool(done)])
                    if skill_text is not None:
                        text, level = skill_text(action, info)
                    else:
                        outcome = info.get(outcome_key)
                        text, level = (label if outcome is None else f"{label} → {outcome}"), "INFO"
                    recorder.log_text(f"skill {skills}: {text}", entity="log/skill", level=level)
                    if dependencies is not None:
                        scores = None if scorer is None else scorer(prev, action, obs)
                        dependencies.log(scores, ground_truth=info.get("local_dependencies"))
                    if on_skill_step is not None:
                        on_skill_step(recorder, action, obs, float(reward), info)
                outcome = "success" if info.get("success") else "failure" if info.get("failure") else None
                recorder.log_text(
                    f"episode {recorder.n_episodes - 1} ends after {skills} skills, return "
                    f"{total:g}" + (f": {outcome}" if outcome else ""),
                    entity="log/episode",
                    level="WARN" if outcome == "failure" else "INFO",
                )
        finally:
            if callbacks is not None:
                callbacks.remove(on_control)
        out.append(EpisodeRecord(k, ep_seed, skills, n_control, total, terminated, truncated, dict(info)))
    return out
