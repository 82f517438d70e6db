"""The kitchen's skills: the seed's nine, bound to this scene's arm, entities and cooking state.

The generic skills (`elden_kitchen.skills`) know an arm and targets; this module decides what each of
the nine actions targets, what "held" means (both pads touch one object) and what each skill's
preconditions are:

| index | skill              | target / precondition                                                       |
|-------|--------------------|-----------------------------------------------------------------------------|
| 0     | move_to_butter     | tool at the butter's centre, fingers across it; hand empty, butter solid   |
| 1     | move_to_meatball   | tool at the meatball's centre; hand empty                                   |
| 2     | move_to_pot        | empty hand: above the pot; holding butter or meatball: it above the pot    |
| 3     | move_to_pot_handle | tool on the handle, fingers across it; hand empty                          |
| 4     | move_to_stove      | empty hand: above the burner (the pot's rim if it stands there); holding something: it above |
| 5     | move_to_switch     | tool above the switch's raised end; hand empty                              |
| 6     | grasp              | the nearest graspable (butter, meatball, pot handle) within reach; hand empty |
| 7     | drop               | lower the held object onto what is below it, release, retreat; empty: wait  |
| 8     | toggle             | press the switch's raised end down; hand empty, tool above that end         |

A failed precondition is a failed skill that costs one zero-motion control step
(`SkillParams.fail_time`, as in the original); DROP with an empty, open hand is the deliberate wait
(`SkillParams.dwell`), the scripted policy's way to let the butter melt and the meatball cook.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .entities import ENTITIES, factor_entities
from .errors import ConfigError, InvalidActionError
from .scene import (
    ARM_ACTUATORS,
    ARM_JOINTS,
    COUNTER_TOP_Z,
    FINGER_JOINTS,
    GRIPPER_ACTUATOR,
    arm_home_qpos,
    resolve,
)
from .sim import KitchenSim
from .skills.arm import ArmSpec
from .skills.contact import GeomSet, contact_pairs, lowest_point, touched_by
from .skills.controller import ArmController
from .skills.drop import Drop
from .skills.grasp import Grasp
from .skills.kinematics import kinematic_model
from .skills.move import MoveTo
from .skills.params import SkillParams
from .skills.path import wrap_angle
from .skills.result import SkillResult
from .skills.target import Held, Pose
from .skills.toggle import Toggle

SKILL_NAMES: tuple[str, ...] = (
    "move_to_butter",
    "move_to_meatball",
    "move_to_pot",
    "move_to_pot_handle",
    "move_to_stove",
    "move_to_switch",
    "grasp",
    "drop",
    "toggle",
)
"""The discrete actions of Kitchen-v0, in the seed's order."""

MOVE_TO_BUTTER, MOVE_TO_MEATBALL, MOVE_TO_POT, MOVE_TO_POT_HANDLE, MOVE_TO_STOVE, MOVE_TO_SWITCH = range(6)
GRASP, DROP, TOGGLE = 6, 7, 8

MOVE_TARGETS: dict[int, str] = {
    MOVE_TO_BUTTER: "butter",
    MOVE_TO_MEATBALL: "meatball",
    MOVE_TO_POT: "pot",
    MOVE_TO_POT_HANDLE: "pot_handle",
    MOVE_TO_STOVE: "stove",
    MOVE_TO_SWITCH: "switch",
}
"""Which entity each MOVE_TO targets."""

GRASPABLE = tuple(e.name for e in factor_entities() if e.grip is not None)
"""Objects the hand can hold (the pot by its handle): the entities with a `grip` (`entities.GRASPABLE`)."""
GRASP_PERIOD: dict[str, float | None] = {e.name: e.grip_period for e in ENTITIES if e.grip is not None}
"""The symmetry of each graspable's grasp heading [rad] (None: any heading)."""

PANDA = ArmSpec(
    arm_joints=ARM_JOINTS,
    arm_actuators=ARM_ACTUATORS,
    gripper_actuator=GRIPPER_ACTUATOR,
    tcp_site="panda/tcp",
    pad_geoms=("panda/left_pad", "panda/right_pad"),
    hand_bodies=("panda/hand", "panda/left_finger", "panda/right_finger"),
    fingertip_offset=0.011,
)
"""The scene's arm (assets/panda/panda.xml): the pads' far ends are 11 mm beyond the tcp."""

# Arm geoms that can come near the counter or a fixture (the upper arm stays far above them), and
# the fixed obstacles the IK keeps them from. The switch's rocker is left out: TOGGLE presses it.
_NEAR_GEOMS = (
    "panda/link5_body",
    "panda/link5_wrist",
    "panda/link6_body",
    "panda/link6_arm",
    "panda/link7_flange",
    "panda/hand_palm",
    "panda/hand_mount",
    "panda/left_finger_body",
    "panda/left_pad",
    "panda/right_finger_body",
    "panda/right_pad",
)
_OBSTACLES = ("counter_top", "stove/base", "stove/burner", "switch/housing")


@dataclass(frozen=True)
class KitchenSkillParams:
    """Where the kitchen's MOVE_TO targets sit, on top of the generic `SkillParams`.

    hover: height of the hand's lowest point above a pot's rim, a burner or a switch when moving there
        empty-handed [m]
    carry_over_pot: height of a held object's lowest point above the pot's rim at MOVE_TO pot [m]
    carry_over_burner: height of a held object's lowest point above the burner at MOVE_TO stove [m]
    switch_margin: how far past the cooking logic's on/off angle TOGGLE pushes the hinge [rad]
    carry_reach: (min, max) horizontal distance of the hand from the arm's base when it sets the pot
        down [m]: the pot is turned about its handle until the hand is inside
    preshape_margin: gap between each pad and the object when the hand arrives to grasp it [m]
    skills: the generic skills' parameters
    """

    hover: float = 0.04
    carry_over_pot: float = 0.02
    carry_over_burner: float = 0.02
    switch_margin: float = 0.05
    carry_reach: tuple[float, float] = (0.30, 0.62)
    preshape_margin: float = 0.012
    skills: SkillParams = field(default_factory=SkillParams)

    def __post_init__(self) -> None:
        for name in ("hover", "carry_over_pot", "carry_over_burner", "switch_margin", "preshape_margin"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"KitchenSkillParams.{name} must be > 0, got {getattr(self, name)}")
        lo, hi = self.carry_reach
        if not 0 < lo < hi:
            raise ConfigError(
                f"KitchenSkillParams.carry_reach must be (min, max) with 0 < min < max [m], got {self.carry_reach}"
            )


@dataclass(frozen=True)
class MoveTarget:
    """Where the last MOVE_TO aimed: the tool's pose, or, with `held`, where the held object's frame
    goes (`pose.position`; `pose.yaw` is then the tool's heading)."""

    pose: Pose
    held: str | None


@dataclass(frozen=True)
class SkillReport:
    """What a kitchen skill did, for the ground truth (`KitchenSkills.perform`).

    result: the generic skill's outcome
    targets: the factors whose poses set the skill's motion: MOVE_TO's entity (MOVE_TO switch and
        TOGGLE: the switch and the stove, whose latch picks the end to press), GRASP's object once held
    carried: the objects whose motion that goal set too: what the hand held, else the rocker a TOGGLE
        presses
    held: what the hand holds after the skill (None: nothing)
    """

    result: SkillResult
    targets: tuple[str, ...]
    carried: tuple[str, ...]
    held: str | None


def _heading(v: np.ndarray) -> float:
    return float(np.arctan2(v[1], v[0]))


def _nearest_equivalent(yaw: float, preferred: float, period: float) -> float:
    """The yaw equivalent to `yaw` modulo `period` closest to `preferred` [rad]."""
    return preferred + float((yaw - preferred + period / 2) % period - period / 2)


class KitchenSkills:
    """The nine skills on one `KitchenSim` (the controller steps the sim with `sim.step`)."""

    def __init__(self, sim: KitchenSim, params: KitchenSkillParams | None = None):
        self.sim = sim
        self.params = params or KitchenSkillParams()
        m, ids = sim.model, sim.ids
        # Fingers welded half open in the IK model: where a grasp approach has them (see `preshape`).
        self.ik_model = kinematic_model(sim.scene.xml, ARM_JOINTS, weld_at={j: 0.03 for j in FINGER_JOINTS})
        self.controller = ArmController(
            m,
            sim.data,
            PANDA,
            sim.step,
            self.params.skills,
            ik_model=self.ik_model,
            collision_pairs=[(_NEAR_GEOMS, _OBSTACLES)],
            posture=arm_home_qpos(m)[:7],
            surface_z=COUNTER_TOP_Z,
        )
        self.move, self.grasp = MoveTo(self.controller), Grasp(self.controller)
        self.drop, self.toggle = Drop(self.controller), Toggle(self.controller)
        grippable = [e for e in factor_entities(sim.scene.entities) if e.grip is not None]
        self.objects = {
            e.name: Held(ids.entity(e.name).body, GeomSet(m, ids.entity(e.name).geoms), e.name)
            for e in grippable
        }
        self._base = np.array(sim.data.xpos[m.body("panda/link0").id][:2])
        # Half width the fingers close across [m]: the butter's face, the meatball, the handle's side.
        half = {
            e.name: float(m.geom_size[resolve(m, "geom", f"{e.name}/{e.grip}")][e.grip_axis])
            for e in grippable
        }
        self.preshape = {k: v + self.params.preshape_margin for k, v in half.items()}
        # The Panda's tool heading is about joint1 + (home joint7 - joint7) in a top-down pose: the
        # wrist's "winding" (tool yaw minus the heading from the base) must stay inside joint7's range.
        j7 = ids.arm_joints[6]
        self._q7_adr = int(m.jnt_qposadr[j7])
        self._q7_home = float(arm_home_qpos(m)[6])
        lo7, hi7 = (float(v) for v in m.jnt_range[j7])
        margin = 0.3
        self._wind_band = (self._q7_home - hi7 + margin, self._q7_home - lo7 - margin)
        self.last_result: SkillResult | None = None
        self.last_target: MoveTarget | None = None

    # -- what the hand holds and where things are ----------------------------------------------
    def held(self) -> str | None:
        """The object both pads touch ("butter", "meatball", "pot"), or None."""
        pairs = contact_pairs(self.sim.data)
        pads = self.controller.pads
        left, right = touched_by(pairs, pads[0]), touched_by(pairs, pads[1])
        for name, obj in self.objects.items():
            if not left.isdisjoint(obj.geoms.members) and not right.isdisjoint(obj.geoms.members):
                return name
        return None

    def preferred_yaw(self, point: np.ndarray) -> float:
        """The tool heading the arm reaches `point` with from its home pose: facing away from the base."""
        return _heading(np.asarray(point)[:2] - self._base)

    def winding(self) -> float:
        """The wrist's winding [rad]: tool yaw minus the tool's heading from the base, unwrapped by joint7."""
        pos, _ = self.controller.tool_pose()
        rel = wrap_angle(self.controller.tool_yaw() - self.preferred_yaw(pos))
        estimate = self._q7_home - float(self.sim.data.qpos[self._q7_adr])
        return rel + 2 * np.pi * round((estimate - rel) / (2 * np.pi))

    def plan_yaw(
        self, tool_target: np.ndarray, yaw: float | None = None, period: float = 2 * np.pi
    ) -> tuple[float, float]:
        """(yaw, turn) for a tool move to `tool_target`: the heading equivalent to `yaw` modulo `period`
        (any heading if None) whose winding stays inside joint7's range and closest to the current one,
        and the total turn [rad] that gets there without winding the wrist through its limit."""
        lo, hi = self._wind_band
        r0 = self.winding()
        pos, _ = self.controller.tool_pose()
        phi0, phi1 = self.preferred_yaw(pos), self.preferred_yaw(tool_target)
        if yaw is None:
            r1 = float(np.clip(r0, lo, hi))
        else:
            base = wrap_angle(yaw - phi1)
            k = np.arange(-int(np.ceil(4 * np.pi / period)), int(np.ceil(4 * np.pi / period)) + 1)
            cands = base + k * period
            inside = cands[(cands >= lo) & (cands <= hi)]
            pool = inside if inside.size else cands
            r1 = float(pool[np.argmin(np.abs(pool - (r0 if inside.size else np.clip(r0, lo, hi))))])
        turn = wrap_angle(phi1 - phi0) + r1 - r0
        return wrap_angle(self.controller.tool_yaw() + turn), turn

    def grasp_pose(self, name: str) -> Pose:
        """Where the tool closes on "butter", "meatball" or "pot" (its handle)."""
        d, ids = self.sim.data, self.sim.ids
        if name == "pot":
            p = d.site_xpos[ids.handle_site].copy()
            axis = d.xmat[ids.pot_body].reshape(3, 3)[:, 0]
            return Pose(p, _nearest_equivalent(_heading(axis), self.preferred_yaw(p), np.pi))
        body = ids.butter_body if name == "butter" else ids.meatball_body
        p = d.xpos[body].copy()
        if name == "meatball":
            # The fingers' slide axis along the arm's radius (the tool's x axis across it, a winding
            # of +pi/2): a carry swings the hand around the base, and the ball's centripetal load then
            # presses it into the outer pad instead of pulling it along both pads, which MuJoCo's
            # velocity-level friction lets a ball creep along (~1-4 mm per carry, out of the grip
            # after ~10 carries). MOVE_TO_MEATBALL turns the wrist there; GRASP keeps the heading.
            return Pose(p, wrap_angle(self.preferred_yaw(p) + np.pi / 2))
        # A cube: any body axis lying flat gives its heading, modulo a quarter turn.
        axes = d.xmat[body].reshape(3, 3)
        flat = axes[:, int(np.argmin(np.abs(axes[2])))]
        return Pose(p, _nearest_equivalent(_heading(flat), self.preferred_yaw(p), np.pi / 2))

    def pot_top(self) -> tuple[np.ndarray, float, float]:
        """(pot centre (3,) on its floor, floor z, rim z) in the world [m]."""
        d, ids, g = self.sim.data, self.sim.ids, self.sim.geometry
        p, R = d.xpos[ids.pot_body], d.xmat[ids.pot_body].reshape(3, 3)
        floor = p + R[:, 2] * g.floor_z
        return floor, float(floor[2]), float((p + R[:, 2] * g.rim_z)[2])

    def switch_press(self) -> tuple[int, float, int]:
        """(press site, target hinge angle, sign) of the press that flips the switch's latch."""
        ids, c = self.sim.ids, self.sim.cooking
        lo, hi = self.sim.model.jnt_range[ids.switch_joint]
        margin = self.params.switch_margin
        if self.sim.cooking_state.switch_on:
            return ids.press_off_site, max(c.switch_off_angle - margin, 0.9 * lo), -1
        return ids.press_on_site, min(c.switch_on_angle + margin, 0.9 * hi), 1

    def over_pot(self, name: str, tolerance: float = 0.02) -> bool:
        """The object `name` is within `tolerance` [m] of the pot's axis, above its rim."""
        centre, _, rim = self.pot_top()
        p = self.sim.data.xpos[self.objects[name].body]
        return bool(np.linalg.norm(p[:2] - centre[:2]) <= tolerance and p[2] > rim)

    def pot_over_burner(self, tolerance: float = 0.02) -> bool:
        d, ids = self.sim.data, self.sim.ids
        return bool(np.linalg.norm(d.xpos[ids.pot_body][:2] - d.site_xpos[ids.burner_site][:2]) <= tolerance)

    # -- the nine skills ----------------------------------------------------------------------
    def run(self, index: int) -> SkillResult:
        """Run skill `index` (see SKILL_NAMES) to its end."""
        if (
            isinstance(index, bool)
            or not isinstance(index, int | np.integer)
            or not 0 <= index < len(SKILL_NAMES)
        ):
            raise InvalidActionError(f"skill index must be an int in [0, {len(SKILL_NAMES)}), got {index!r}")
        index = int(index)
        name = SKILL_NAMES[index]
        self.last_target = None
        if index in MOVE_TARGETS:
            result = self._move_to(MOVE_TARGETS[index], name)
        elif index == GRASP:
            result = self._grasp(name)
        elif index == DROP:
            result = self._drop(name)
        else:
            result = self._toggle(name)
        self.last_result = result
        return result

    def perform(self, index: int) -> SkillReport:
        """Run skill `index` like `run`, and report what it read and carried (`SkillReport`)."""
        held_before = self.held()
        result = self.run(index)
        held = self.held()
        index = int(index)
        targets: tuple[str, ...] = ()
        if index in MOVE_TARGETS:
            t = MOVE_TARGETS[index]
            targets = ("switch", "stove") if t == "switch" else ("pot",) if t == "pot_handle" else (t,)
        elif index == GRASP:
            targets = (held,) if held else ()
        elif index == TOGGLE:
            targets = ("switch", "stove")
        pressed = ("switch",) if index == TOGGLE else ()
        return SkillReport(result, targets, (held_before,) if held_before else pressed, held)

    def _precondition(self, name: str, reason: str) -> SkillResult:
        self.controller.begin()
        return self.controller.fail(name, f"precondition: {reason}")

    def _move_to(self, target: str, name: str) -> SkillResult:
        kp, held = self.params, self.held()
        d, ids, tip = self.sim.data, self.sim.ids, PANDA.fingertip_offset
        if target in ("butter", "meatball", "pot_handle", "switch") and held is not None:
            return self._precondition(name, f"the hand holds the {held}; DROP it first")
        if target == "butter" and self.sim.cooking_state.butter_melted:
            return self._precondition(name, "the butter has melted")
        if target in ("butter", "meatball", "pot_handle"):
            obj = "pot" if target == "pot_handle" else target
            grasp = self.grasp_pose(obj)
            # The move turns to `grasp_pose`'s heading modulo the grip's symmetry. A grip with none
            # (the ball: any heading holds it) still takes that heading, modulo a full turn: the
            # winding of +pi/2 (its -pi/2 equivalent would put joint7 near its upper limit).
            period = GRASP_PERIOD[obj] or 2 * np.pi
            return self._move(grasp.position, grasp.yaw, period, name, self.preshape[obj])
        if target == "switch":
            site, _, _ = self.switch_press()
            return self._move(d.site_xpos[site] + [0.0, 0.0, tip + kp.hover], None, 2 * np.pi, name)
        if target == "pot":
            if held == "pot":
                return self._precondition(name, "the hand holds the pot itself")
            centre, _, rim = self.pot_top()
            if held is None:
                return self._move(
                    np.array([centre[0], centre[1], rim + kp.hover + tip]), None, 2 * np.pi, name
                )
            obj = self.objects[held]
            drop_below = d.xpos[obj.body][2] - _lowest(self, obj)
            p = np.array([centre[0], centre[1], rim + kp.carry_over_pot + drop_below])
            return self._carry(obj, p, name)
        # stove: above the burner, or above the pot's rim when the pot stands on it
        burner = d.site_xpos[ids.burner_site].copy()
        if held != "pot" and self.pot_over_burner(tolerance=self.sim.geometry.burner_radius):
            burner[2] = max(burner[2], self.pot_top()[2])
        if held is None:
            return self._move(burner + [0.0, 0.0, kp.hover + tip], None, 2 * np.pi, name)
        obj = self.objects[held]
        p = burner + [0.0, 0.0, kp.carry_over_burner + d.xpos[obj.body][2] - _lowest(self, obj)]
        return self._carry(obj, p, name)

    def _move(
        self, position: np.ndarray, yaw: float | None, period: float, name: str, opening: float | None = None
    ) -> SkillResult:
        yaw, turn = self.plan_yaw(position, yaw, period)
        self.last_target = MoveTarget(Pose(position, yaw), None)
        return self.move(Pose(position, yaw), turn=turn, opening=opening, name=name)

    def _carry(self, obj: Held, goal: np.ndarray, name: str) -> SkillResult:
        """Bring `obj` to `goal`. Butter and meatball keep the wrist's winding; the pot turns as little
        as keeps the hand in comfortable reach of the base and clear of the switch."""
        ctl, kp = self.controller, self.params
        pos, rot = ctl.tool_pose()
        offset = rot.T @ (self.sim.data.xpos[obj.body] - pos)
        yaw0, r0 = ctl.tool_yaw(), self.winding()
        lo, hi = self._wind_band
        phi0 = self.preferred_yaw(pos)
        switch = self.sim.data.xpos[self.sim.ids.switch_body][:2]
        turns = np.linspace(-np.pi, np.pi, 33 if obj.name == "pot" else 65)  # (k,) candidate turns
        yaw = yaw0 + turns
        c, s = np.cos(yaw), np.sin(yaw)
        # The tool position that puts the object at the goal, for each heading (rotation_z_down's xy).
        tool = goal[:2] - np.stack([c * offset[0] + s * offset[1], s * offset[0] - c * offset[1]], axis=1)
        rel = tool - self._base
        heading = np.arctan2(rel[:, 1], rel[:, 0])
        r1 = r0 + turns - ((heading - phi0 + np.pi) % (2 * np.pi) - np.pi)
        cost = 100.0 * (np.maximum(0.0, lo - r1) + np.maximum(0.0, r1 - hi))
        if obj.name == "pot":
            reach = np.linalg.norm(rel, axis=1)
            cost += np.abs(turns) + 100.0 * (
                np.maximum(0.0, reach - kp.carry_reach[1]) + np.maximum(0.0, kp.carry_reach[0] - reach)
            )
            cost += 100.0 * np.maximum(0.0, 0.10 - np.linalg.norm(tool - switch, axis=1))
        else:
            cost += np.abs(r1 - r0)
        best = float(turns[int(np.argmin(cost))])
        self.last_target = MoveTarget(Pose(goal, wrap_angle(yaw0 + best)), obj.name)
        return self.move(Pose(goal, wrap_angle(yaw0 + best)), held=obj, turn=best, name=name)

    def _grasp(self, name: str) -> SkillResult:
        held = self.held()
        if held is not None:
            return self._precondition(name, f"the hand already holds the {held}")
        tool, _ = self.controller.tool_pose()
        candidates = [o for o in self.objects if not (o == "butter" and self.sim.cooking_state.butter_melted)]
        poses = {o: self.grasp_pose(o) for o in candidates}
        nearest = min(candidates, key=lambda o: float(np.linalg.norm(poses[o].position - tool)))
        period = GRASP_PERIOD[nearest]
        return self.grasp(
            self.objects[nearest], poses[nearest], period=period, opening=self.preshape[nearest], name=name
        )

    def _drop(self, name: str) -> SkillResult:
        held = self.held()
        if held is None:
            return self.drop(None, name=name)
        d, ids = self.sim.data, self.sim.ids
        obj = self.objects[held]
        p = d.xpos[obj.body]
        burner = d.site_xpos[ids.burner_site]
        stove_top = float(d.xpos[ids.stove_body][2] + 0.04)  # the base's top (stove.xml)
        if held != "pot" and self.over_pot(held, tolerance=self.sim.geometry.inner_radius - 0.02):
            landing = self.pot_top()[1]
        elif np.linalg.norm(p[:2] - burner[:2]) <= self.sim.geometry.burner_radius:
            landing = float(burner[2])
        elif np.all(np.abs(p[:2] - d.xpos[ids.stove_body][:2]) <= 0.12):
            landing = stove_top
        else:
            landing = COUNTER_TOP_Z
        return self.drop(obj, landing_z=landing, name=name)

    def _toggle(self, name: str) -> SkillResult:
        held = self.held()
        if held is not None:
            return self._precondition(name, f"the hand holds the {held}; DROP it first")
        site, angle, sign = self.switch_press()
        return self.toggle(self.sim.ids.switch_joint, site, angle, sign, name=name)


def _lowest(skills: KitchenSkills, obj: Held) -> float:
    return lowest_point(skills.sim.model, skills.sim.data, obj.geoms.ids)


__all__ = [
    "DROP",
    "GRASP",
    "GRASPABLE",
    "MOVE_TARGETS",
    "PANDA",
    "SKILL_NAMES",
    "TOGGLE",
    "KitchenSkillParams",
    "KitchenSkills",
    "MoveTarget",
    "SkillReport",
]
