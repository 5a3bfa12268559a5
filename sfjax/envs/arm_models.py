"""The MJCF an arm is read from, and the edits a researcher makes to it.

An arm is a model's text (a file of the user's, or the bundled ``reacher.xml``) and ``EDITS``
applied to its spec before it compiles (``compiled``), so that ``--arm gear=100`` and a copy of the
file with ``gear="100"`` take one path. ``record`` is what a run keeps of its arm: the text, the
edits and the closed form's constants, enough to build the same arm again.
"""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np

from sfjax.envs import arm as arm_lib

# field -> (what it sets, the least value physics allows, whether that value is allowed); applied
# in this order: the lengths stretch their links' geoms first, so a mass edit scales what they became
EDITS = {
    "upper_length": ("shoulder to elbow (m); the upper arm's geoms stretch with it, their density kept", 0.0, False),
    "forearm_length": ("elbow to fingertip (m); the forearm's geoms stretch with it", 0.0, False),
    "upper_mass": ("the upper arm's mass (kg); its geoms' densities scaled, their shapes kept", 0.0, False),
    "forearm_mass": ("the forearm's mass, fingertip included (kg)", 0.0, False),
    "gear": ("both motors' gear (torque per unit control)", 0.0, False),
    "damping": ("both joints' damping (N m s / rad)", 0.0, True),
    "armature": ("both joints' armature (kg m^2)", 0.0, True),
    "elbow_limit": ("the elbow's range, -VALUE to VALUE (rad)", 0.0, False),
}


def check_edits(edits: dict) -> dict:
    """``edits`` in EDITS' order, each a known field with a finite number that physics allows."""
    for name, value in edits.items():
        if name not in EDITS:
            raise ValueError(f"--arm {name}: no such arm field; fields: {', '.join(EDITS)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"--arm {name}={value}: a finite number expected")
        _, least, allowed = EDITS[name]
        if value < least or (value == least and not allowed):
            raise ValueError(f"--arm {name}={value:g}: must be {'at least' if allowed else 'above'} {least:g}")
    return {name: float(edits[name]) for name in EDITS if name in edits}


GEOMETRIC = ("upper_length", "forearm_length", "elbow_limit")  # what arms of one program may not vary: its reach


def check_random(random: dict, flag: str = "--random-arm") -> tuple:
    """``random`` ({field: [values]}: each episode's arm drawn from their combinations, or, with
    ``flag`` --arm, a sweep's arms) as sorted (field, values) pairs, each value checked as an edit;
    the arm's reach stays one, as goals and drawings need."""
    for name, values in random.items():
        if name in GEOMETRIC:
            raise ValueError(f"{flag} {name}: arms of one program may not change the arm's reach (goals and drawings "
                             f"need one); vary {', '.join(f for f in EDITS if f not in GEOMETRIC)}")
        if not isinstance(values, (list, tuple)) or len(values) < 2 or len(set(values)) != len(values):
            raise ValueError(f"{flag} {name}: two or more distinct values expected, got {values}")
        for value in values:
            check_edits({name: value})
    return tuple((name, tuple(float(v) for v in random[name])) for name in EDITS if name in random)


def combinations(random: dict) -> list[dict]:
    """Every combination of ``random``'s values, as edits; none for no random field."""
    if not random:
        return []
    return [dict(zip(random, values)) for values in itertools.product(*random.values())]


def link_bodies(model: mujoco.MjModel, joint_body: int) -> list[int]:
    """The bodies welded to ``joint_body``: itself and its descendants reached without a joint."""
    def root(b):
        while b not in (joint_body, 0) and model.body_jntnum[b] == 0:
            b = model.body_parentid[b]
        return b

    return [b for b in range(1, model.nbody) if root(b) == joint_body]


def _stretch(spec, model, link: list[int], moved: list[int], ratio: float) -> None:
    for b in moved:
        spec.bodies[b].pos = spec.bodies[b].pos * ratio
    for g in np.flatnonzero(np.isin(model.geom_bodyid, link)):
        geom = spec.geoms[g]
        if not np.isnan(geom.fromto[0]):
            geom.fromto = geom.fromto * ratio
        geom.pos = geom.pos * ratio


def _scale_mass(spec, model, link: list[int], mass: float) -> None:
    ratio = mass / model.body_mass[link].sum()
    for g in np.flatnonzero(np.isin(model.geom_bodyid, link)):
        geom = spec.geoms[g]
        if np.isnan(geom.mass):
            geom.density *= ratio
        else:
            geom.mass *= ratio
    for b in link:
        if spec.bodies[b].explicitinertial:
            spec.bodies[b].mass *= ratio
            spec.bodies[b].inertia = spec.bodies[b].inertia * ratio


def _edit(spec, model: mujoco.MjModel, name: str, value: float) -> None:
    shoulder, elbow = model.jnt_bodyid
    tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "fingertip")
    if name in ("upper_length", "forearm_length"):
        joint_body, end = (shoulder, elbow) if name == "upper_length" else (elbow, tip)
        link = link_bodies(model, joint_body)
        moved = [b for b in link if b != joint_body] + ([elbow] if name == "upper_length" else [])
        _stretch(spec, model, link, moved, value / np.linalg.norm(model.body_pos[end]))
    elif name in ("upper_mass", "forearm_mass"):
        _scale_mass(spec, model, link_bodies(model, shoulder if name == "upper_mass" else elbow), value)
    elif name == "gear":
        for actuator in spec.actuators:
            actuator.gear = np.concatenate([[value], actuator.gear[1:]])
    elif name == "damping":
        for joint in spec.joints:
            joint.damping = np.concatenate([[value], joint.damping[1:]])
    elif name == "armature":
        for joint in spec.joints:
            joint.armature = value
    else:  # elbow_limit
        spec.joints[1].limited = mujoco.mjtLimited.mjLIMITED_TRUE
        spec.joints[1].range = [-value, value]


def compiled(xml: str, edits: dict, source: str) -> mujoco.MjModel:
    """The model of MJCF text ``xml`` (named ``source`` in errors) with ``edits`` applied (checked
    ones: ``check_edits``); ValueError naming what the closed form cannot represent."""
    try:
        spec = mujoco.MjSpec.from_string(xml)
        model = spec.compile()
    except Exception as err:  # MuJoCo's parse and compile errors
        raise ValueError(f"cannot read the arm model {source}: {' '.join(str(err).split())}") from None
    for name, value in edits.items():
        arm_lib.check(model)  # the structure the edits read
        _edit(spec, model, name, value)
        model = spec.compile()
    arm_lib.check(model)
    return model


def record(source: str, xml: str, edits: dict, arm: arm_lib.Arm, random: dict | None = None) -> dict:
    """What a run keeps of its arm: the model's name and text, the edits (and the values an
    episode's arm is drawn from), the closed form's constants (of the edited arm)."""
    constants = {field: np.asarray(getattr(arm, field)).tolist() for field in arm_lib.Arm.__dataclass_fields__}
    drawn = {"random": {k: list(v) for k, v in random.items()}} if random else {}
    return {"model": source, "edits": dict(edits), **drawn, "constants": constants, "xml": xml}


def settings(record: dict | None) -> dict | None:
    """What a run folder's run.json keeps of its arm, for a resume to repeat: the record less the text."""
    return None if record is None else {key: record[key] for key in ("model", "edits", "random", "constants")
                                        if key in record}


def flags(record: dict | None) -> list[str]:
    """The command-line flags that build the arm of ``record`` (none for the bundled arm)."""
    if record is None:
        return []
    model = [] if record["model"] == "reacher.xml" else ["--model", record["model"]]
    edits = [f for name, value in record["edits"].items() for f in ("--arm", f"{name}={value!r}")]  # exact
    return model + edits + [f for name, values in record.get("random", {}).items()
                            for f in ("--random-arm", f"{name}={','.join(map(repr, values))}")]
