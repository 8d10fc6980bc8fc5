"""Physics tables for any MuJoCo env: a config's `physics:` section, applied by a wrapper.

A researcher's own robot gets SALAS's target distribution by declaring, per parameter, which
MjModel field it changes, on which named elements, over which range, and how:

    physics:
      torso_mass: {field: body_mass, names: [torso], range: [0.5, 2.0], mode: scale}
      friction:   {field: geom_friction, names: all, range: [0.5, 1.5], mode: scale}
      gravity:    {field: opt.gravity, range: [0.5, 2.0], mode: scale}

The table becomes `PhysicsParam` rows, drawn by the same `PhysicsSampler` as the SALAS envs'
Table 1 (source = nominal, target = uniform per episode, fixed = given values; bounds checked
the same way). `PhysicsRandomization` applies a draw before every reset, always from the
nominal model (never compounding), with its own generator seeded from the reset seed, and
reports it in `info["physics"]`. `mode: scale` multiplies the nominal values; `absolute`
sets them. How each field is applied:

| field | names are | scale | absolute |
|---|---|---|---|
| body_mass | bodies | mass and inertia x v | mass = v, inertia scaled alike |
| dof_damping | joints (all their dofs) | damping x v | damping = v |
| geom_friction | geoms | all three coefficients x v | sliding coefficient = v |
| actuator_gear | actuators | gear x v | gear = v |
| opt.gravity | (none) | vector x v | magnitude = v, same direction |
| opt.density, opt.viscosity, opt.timestep | (none) | x v | = v |

Names are MuJoCo names, or element indices for unnamed elements; `names: all` (the default)
takes every element (every body but the world).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np

from salas_ray.envs.physics import PhysicsParam, PhysicsSampler

#: field -> (MuJoCo object type of its names or None, smallest value MuJoCo accepts, strict?)
FIELDS: Dict[str, Tuple[Optional[str], float, bool]] = {
    "body_mass": ("body", 0.0, True),
    "dof_damping": ("joint", 0.0, False),
    "geom_friction": ("geom", 0.0, False),
    "actuator_gear": ("actuator", -math.inf, False),
    "opt.gravity": (None, 0.0, False),
    "opt.density": (None, 0.0, False),
    "opt.viscosity": (None, 0.0, False),
    "opt.timestep": (None, 0.0, True),
}
MODES = ("scale", "absolute")
TABLE_FAMILY = "physics table"
_DOFS_PER_JOINT = {0: 6, 1: 3, 2: 1, 3: 1}  # free, ball, slide, hinge


class PhysicsTableError(ValueError):
    """A physics table entry that cannot be applied; the message names the key and the fix."""


@dataclass(frozen=True)
class TableEntry:
    """One row of a physics table, resolved against a model."""

    param: PhysicsParam
    field: str
    mode: str
    index: Optional[np.ndarray]  # element indices (bodies, dofs, geoms, actuators); None for opt.*


def _mujoco_parts(env: gym.Env):
    import mujoco

    base = env.unwrapped
    model, data = getattr(base, "model", None), getattr(base, "data", None)
    if not isinstance(model, mujoco.MjModel) or not isinstance(data, mujoco.MjData):
        raise PhysicsTableError(
            f"physics: {getattr(base.spec, 'id', type(base).__name__)} is not a MuJoCo env (no MjModel/MjData "
            "on env.unwrapped); a physics table needs a Gymnasium MuJoCo env (MujocoEnv) or an env with "
            "`model` and `data` attributes")
    return model, data


def element_names(model, objtype: str) -> List[str]:
    """Every element's name (or its index, for unnamed ones), in index order."""
    import mujoco

    kind = getattr(mujoco.mjtObj, f"mjOBJ_{objtype.upper()}")
    count = {"body": model.nbody, "joint": model.njnt, "geom": model.ngeom, "actuator": model.nu}[objtype]
    return [mujoco.mj_id2name(model, kind, i) or str(i) for i in range(count)]


def _indices(model, name: str, field: str, objtype: str, names: Any) -> np.ndarray:
    available = element_names(model, objtype)
    plural = {"body": "bodies"}.get(objtype, objtype + "s")
    if names is None or names == "all":
        chosen = list(range(1 if objtype == "body" else 0, len(available)))  # bodies: not the world
    elif isinstance(names, (list, tuple)) and names:
        chosen = []
        for item in names:
            key = str(item)
            if key not in available:
                raise PhysicsTableError(f"physics.{name}.names: no {objtype} {item!r} in this model; its "
                                        f"{plural}: {', '.join(available)}")
            chosen.append(available.index(key))
    else:
        raise PhysicsTableError(f"physics.{name}.names: expected 'all' or a non-empty list of {objtype} names, "
                                f"got {names!r}")
    if field == "dof_damping":  # joints -> their dofs
        dofs = [int(model.jnt_dofadr[j]) + d for j in chosen for d in range(_DOFS_PER_JOINT[int(model.jnt_type[j])])]
        return np.asarray(dofs, dtype=np.int64)
    return np.asarray(chosen, dtype=np.int64)


def _nominal(model, field: str, index) -> np.ndarray:
    if field == "opt.gravity":
        return np.array([np.linalg.norm(model.opt.gravity)])
    if field.startswith("opt."):
        return np.array([float(getattr(model.opt, field[4:]))])
    values = getattr(model, field)[index]
    return values[:, 0] if values.ndim == 2 else values


def parse_table(table: Mapping[str, Any], env: gym.Env) -> Tuple[TableEntry, ...]:
    """Check a config's `physics:` table against `env`'s model; raise PhysicsTableError naming the key."""
    model, _ = _mujoco_parts(env)
    entries = []
    for name, spec in table.items():
        where = f"physics.{name}"
        if not isinstance(spec, Mapping):
            raise PhysicsTableError(f"{where}: expected a mapping with field, range and mode, got {spec!r}")
        unknown = set(spec) - {"field", "names", "range", "mode", "default"}
        if unknown:
            raise PhysicsTableError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: field, names, range, mode, "
                                    "default")
        field = spec.get("field")
        if field not in FIELDS:
            raise PhysicsTableError(f"{where}.field: unknown field {field!r}; allowed: {', '.join(FIELDS)}")
        mode = spec.get("mode", "scale")
        if mode not in MODES:
            raise PhysicsTableError(f"{where}.mode: must be scale or absolute, got {mode!r}")
        bounds = spec.get("range")
        if (not isinstance(bounds, (list, tuple)) or len(bounds) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in bounds)):
            raise PhysicsTableError(f"{where}.range: expected [low, high] (numbers), got {bounds!r}")
        low, high = float(bounds[0]), float(bounds[1])
        if not low < high:
            raise PhysicsTableError(f"{where}.range: low must be below high, got [{low}, {high}]")
        objtype, minimum, strict = FIELDS[field]
        if objtype is None and spec.get("names") not in (None, "all"):
            raise PhysicsTableError(f"{where}.names: {field} is one value of the model, it takes no names")
        index = None if objtype is None else _indices(model, name, field, objtype, spec.get("names"))
        nominal = _nominal(model, field, index)
        extremes = (nominal * low, nominal * high) if mode == "scale" else (np.full_like(nominal, low),
                                                                            np.full_like(nominal, high))
        lowest = min(float(np.min(e)) for e in extremes)
        if lowest < minimum or (strict and lowest <= minimum):
            raise PhysicsTableError(f"{where}.range: [{low}, {high}] ({mode}) gives {field} values down to {lowest:g}, "
                                    f"but MuJoCo needs {field} {'>' if strict else '>='} {minimum:g}")
        default = spec.get("default", 1.0 if mode == "scale" else None)
        if default is None:
            if not np.allclose(nominal, nominal[0]):
                raise PhysicsTableError(f"{where}.default: the nominal {field} values differ ({nominal.tolist()}); "
                                        "give the value that means 'nominal' as default")
            default = float(nominal[0])
        if not low <= float(default) <= high:
            raise PhysicsTableError(f"{where}.default: {default} is outside range [{low}, {high}]")
        description = f"{field} ({mode})" + ("" if objtype is None else f" of {len(index)} {objtype} element(s)")
        entries.append(TableEntry(PhysicsParam(str(name), low, high, float(default), description, mode),
                                  field, mode, index))
    if not entries:
        raise PhysicsTableError("physics: the table is empty; declare at least one parameter or leave it out")
    return tuple(entries)


class PhysicsRandomization(gym.Wrapper):
    """Applies a physics table to a MuJoCo env before every reset (source / target / fixed).

    Values are drawn from the wrapper's own generator, seeded from the reset seed (so a run
    is reproducible from its env seed, and the env's own reset noise stream is untouched),
    and applied relative to the nominal model saved at construction.
    """

    def __init__(self, env: gym.Env, table: Mapping[str, Any], physics: Any = "source"):
        super().__init__(env)
        self.entries = parse_table(table, env)
        self.sampler = PhysicsSampler(TABLE_FAMILY, physics, params=tuple(e.param for e in self.entries))
        self.physics_family = TABLE_FAMILY
        model, _ = _mujoco_parts(env)
        self._nominal = {name: np.array(getattr(model, name)).copy()
                         for name in ("body_mass", "body_inertia", "dof_damping", "geom_friction", "actuator_gear")}
        self._nominal_opt = {k: np.array(getattr(model.opt, k)).copy() for k in ("gravity", "density", "viscosity",
                                                                               "timestep")}
        self._rng: Optional[np.random.Generator] = None
        self.physics_values = dict(self.sampler.defaults)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(np.random.SeedSequence(None if seed is None else [int(seed), 0x5A1A5]))
        sampler = self.sampler
        if options and "physics" in options:
            sampler = PhysicsSampler(TABLE_FAMILY, options["physics"], params=self.sampler.params)
        values = sampler.sample(self._rng)
        self.apply(values)
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, {**info, "physics": dict(values)}

    def apply(self, values: Mapping[str, float]) -> None:
        """Set the model to nominal, then apply every entry's value."""
        import mujoco

        model, data = _mujoco_parts(self.env)
        for name, nominal in self._nominal.items():
            getattr(model, name)[:] = nominal
        model.opt.gravity[:] = self._nominal_opt["gravity"]
        for key in ("density", "viscosity", "timestep"):
            setattr(model.opt, key, float(self._nominal_opt[key]))
        for entry in self.entries:
            _apply(model, entry, float(values[entry.param.name]), self._nominal, self._nominal_opt)
        mujoco.mj_setConst(model, data)
        self.physics_values = dict(values)

    # Exact resume (td3.env_state): the draw, the generator; the model is rebuilt from the draw.
    def get_env_state(self) -> Dict[str, Any]:
        return {"values": dict(self.physics_values), "rng": None if self._rng is None else self._rng.bit_generator.state}

    def set_env_state(self, state: Dict[str, Any]) -> None:
        self.apply(state["values"])
        if state["rng"] is not None:
            self._rng = np.random.default_rng()
            self._rng.bit_generator.state = state["rng"]


def _apply(model, entry: TableEntry, v: float, nominal, nominal_opt) -> None:
    field, idx, scale = entry.field, entry.index, entry.mode == "scale"
    if field == "body_mass":
        factor = v if scale else v / np.where(nominal["body_mass"][idx] > 0, nominal["body_mass"][idx], 1.0)
        model.body_mass[idx] = nominal["body_mass"][idx] * factor
        model.body_inertia[idx] = nominal["body_inertia"][idx] * np.reshape(factor, (-1, 1))
    elif field == "dof_damping":
        model.dof_damping[idx] = nominal["dof_damping"][idx] * v if scale else v
    elif field == "geom_friction":
        if scale:
            model.geom_friction[idx] = nominal["geom_friction"][idx] * v
        else:
            model.geom_friction[idx, 0] = v
    elif field == "actuator_gear":
        model.actuator_gear[idx, 0] = nominal["actuator_gear"][idx, 0] * v if scale else v
    elif field == "opt.gravity":
        g = nominal_opt["gravity"]
        norm = float(np.linalg.norm(g))
        model.opt.gravity[:] = g * v if scale else (g / norm * v if norm > 0 else g)
    else:
        key = field[4:]
        setattr(model.opt, key, float(nominal_opt[key]) * v if scale else v)


def table_params(table: Mapping[str, Any], env_id: str, env_kwargs: Optional[Mapping[str, Any]] = None
                 ) -> Tuple[PhysicsParam, ...]:
    """The PhysicsParam rows of a table for `env_id` (validates it on one throwaway env)."""
    env = gym.make(env_id, **dict(env_kwargs or {}))
    try:
        return tuple(e.param for e in parse_table(table, env))
    finally:
        env.close()


def make_env(env_id: str, env_config: Optional[Mapping[str, Any]] = None) -> gym.Env:
    """One env from a pipeline env_config: a SALAS env takes `physics` itself; any other env
    gets `physics_table` (+ `physics`) through PhysicsRandomization; the rest are gym kwargs."""
    config = {k: v for k, v in dict(env_config or {}).items() if k != "num_envs"}
    from salas_ray.envs.registration import is_salas_env

    if is_salas_env(env_id):
        config.pop("physics_table", None)
        return gym.make(env_id, **config)
    table = config.pop("physics_table", None)
    physics = config.pop("physics", "source")
    env = gym.make(env_id, **config)
    if table:
        return PhysicsRandomization(env, table, physics)
    if physics != "source":
        env.close()
        raise PhysicsTableError(f"physics={physics!r}: {env_id} has no physics table; declare one under `physics:` "
                                "in the experiment config (see `salas envs`)")
    return env


def ray_creator(env_id: str):
    """A picklable RLlib env creator for `env_id` that understands physics tables."""
    import functools

    return functools.partial(make_env, env_id)


def register_table_env(env_id: str) -> None:
    """Let RLlib build `env_id` through make_env (Ray's env registry wins over gym ids)."""
    from ray.tune.registry import register_env

    register_env(env_id, ray_creator(env_id))


_EFFECT = {
    "body_mass": "scale: mass and inertia x v; absolute: mass = v (inertia alike)",
    "dof_damping": "damping of the joints' dofs x v, or = v",
    "geom_friction": "scale: all three coefficients x v; absolute: sliding coefficient = v",
    "actuator_gear": "gear x v, or = v",
    "opt.gravity": "scale: the vector x v; absolute: its magnitude = v",
    "opt.density": "medium density x v, or = v",
    "opt.viscosity": "medium viscosity x v, or = v",
    "opt.timestep": "simulation timestep x v, or = v",
}


def describe_fields() -> Sequence[str]:
    """Lines for `salas envs`: what a physics table can change."""
    plural = {"body": "bodies"}
    return [f"{field:<14} {'names: ' + plural.get(objtype, objtype + 's') if objtype else 'no names':<18}"
            f"{_EFFECT[field]}" for field, (objtype, _, _) in FIELDS.items()]
