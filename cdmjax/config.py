"""Model configuration: static sizes (`SimConfig`), dynamic numbers (`ModelParams`), presets.

Everything that fixes an array shape or a loop count lives in `SimConfig` (hashable,
passed as a static argument); every number one may want to sweep lives in
`ModelParams` (a pytree, so it can be vmapped). Defaults are the paper simulator's values;
see ``docs/model.md`` for each choice and the measurement behind it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import jax.numpy as jnp
from flax import struct

BODY_MODELS = ("overlap", "contact")
SWITCHES = ("listen_during_exploration", "broadcast_while_receiving", "avoid_from_heading", "refresh_known_sender",
            "walk_timers_twice", "vector_avoidance")


@struct.dataclass
class SimConfig:
    """Static configuration: counts, step length and sensing schedules.

    Attributes:
        n_robots: swarm size N.
        queue_size: message-queue capacity |Q|max (4 in the paper).
        grid_tiles: tiles per arena side (20 tiles of 10 cm).
        dt: simulation step in seconds (0.05 s = the paper simulator's 20 Hz).
        proximity_period: seconds between proximity-sensor polls.
        ground_period: seconds between ground samples during exploration.
        broadcast_period: seconds between broadcasts during dissemination
            (broadcasts happen on a global clock tick; dt means every step).
        body_model: "overlap" (bodies may overlap, moves leaving the arena are
            skipped) or "contact" (overlaps resolved, robots stop at walls).
        listen_during_exploration: robots keep listening after their first receive
            window (the paper simulator's behaviour); False listens only in receive
            windows (the ARGoS code).
        broadcast_while_receiving: a disseminating robot keeps broadcasting through its
            final receive window (the paper simulator); False stops sending when it
            opens (the paper's text: "after sending its opinion, a robot receives").
        avoid_from_heading: the avoidance turn of 180 deg + U[-a, a] is measured from the
            heading (the paper's text); False (the paper simulator) from the nearest
            ray's direction.
        refresh_known_sender: a known sender's queue entry takes its newer opinion
            (slot and order kept; the default, chosen on the paper's whole Table 1,
            docs/fidelity.md); False keeps the first-heard entry (the ARGoS code, and
            cdmjax's results before the default changed).
        walk_timers_twice: the random walk's straight and rotation timers are counted
            down twice per step (2 dt), so its segments last half their nominal time, as
            in the original ARGoS code; False (the default, the model as specified)
            counts them down once.
        vector_avoidance: the original ARGoS code's obstacle avoidance instead of the
            paper's: the rays' graded IR readings are summed as a vector (the mean over
            rays, sensors.vector_reading) and, unless it points within
            `avoid_straight_angle` of straight ahead with a length below `avoid_delta`,
            the robot pivots on one wheel away from it, overriding the walk (whose
            timers run on) for as long as the reading says so; no avoidance turn
            target, no unstuck state. False (the default): the paper's avoidance.
        decision_window: how many of the newest queue entries a decision reads (0, the
            default: all of them). With refresh_known_sender off and a queue wide enough
            for every sender (queue_size >= n_robots - 1), 2 reads what the original
            ARGoS code's rules read: the last two senders of its list of every sender
            heard once (docs/fidelity.md, "VM against the original code"); |Q|max of
            the inputs stays queue_size.
        contact_passes: passes of the contact solver per step (body_model "contact"):
            each pushes every overlapping pair apart and keeps the bodies inside the
            walls. One pass suffices while robots avoid by turning on the spot; robots
            that pivot forward into each other (vector_avoidance) need more.

    The switches are static: each value compiles its own kernel, with no work spent on
    the branch not taken. Constructing a SimConfig validates it (ValueError).
    """

    n_robots: int = struct.field(pytree_node=False, default=20)
    queue_size: int = struct.field(pytree_node=False, default=4)
    grid_tiles: int = struct.field(pytree_node=False, default=20)
    dt: float = struct.field(pytree_node=False, default=0.05)
    proximity_period: float = struct.field(pytree_node=False, default=0.15)
    ground_period: float = struct.field(pytree_node=False, default=0.2)
    broadcast_period: float = struct.field(pytree_node=False, default=1.0)
    body_model: str = struct.field(pytree_node=False, default="overlap")
    listen_during_exploration: bool = struct.field(pytree_node=False, default=True)
    broadcast_while_receiving: bool = struct.field(pytree_node=False, default=True)
    avoid_from_heading: bool = struct.field(pytree_node=False, default=False)
    refresh_known_sender: bool = struct.field(pytree_node=False, default=True)
    walk_timers_twice: bool = struct.field(pytree_node=False, default=False)
    vector_avoidance: bool = struct.field(pytree_node=False, default=False)
    contact_passes: int = struct.field(pytree_node=False, default=1)
    decision_window: int = struct.field(pytree_node=False, default=0)

    def __post_init__(self):
        self.validate()

    def every(self, period: float) -> int:
        """Number of steps between two events of the given period.

        A period must be a whole number of steps (to 1e-6 of a step); `validate`
        rejects one that is not, rather than rounding 0.15 s / 0.1 s = 1.4999... to
        whichever side floating point happens to fall."""
        return steps_of(period, self.dt)

    def periods(self) -> dict[str, tuple[float, int]]:
        """Each sensing/broadcast period as (seconds, steps)."""
        return {name: (getattr(self, name), self.every(getattr(self, name)))
                for name in ("proximity_period", "ground_period", "broadcast_period")}

    def n_steps(self, duration: float) -> int:
        """Number of steps that simulate `duration` seconds."""
        return int(round(duration / self.dt))

    def validate(self) -> "SimConfig":
        """Raise ValueError on inconsistent static settings; return self."""
        if self.n_robots < 2:
            raise ValueError(f"n_robots must be >= 2, got {self.n_robots}")
        if self.n_robots % 2:
            raise ValueError(
                f"n_robots must be even for a 50/50 initial opinion split, got {self.n_robots}"
            )
        if self.queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {self.queue_size}")
        if not self.dt > 0:
            raise ValueError(f"dt must be positive, got {self.dt}")
        for name in ("proximity_period", "ground_period", "broadcast_period"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
            steps_of(getattr(self, name), self.dt, name)
        if not (isinstance(self.decision_window, int) and 0 <= self.decision_window <= self.queue_size):
            raise ValueError(f"decision_window must be an int in [0, queue_size = {self.queue_size}] (0: the whole "
                             f"queue), got {self.decision_window!r}")
        if not (isinstance(self.contact_passes, int) and self.contact_passes >= 1):
            raise ValueError(f"contact_passes must be an int >= 1, got {self.contact_passes!r}")
        if self.body_model not in BODY_MODELS:
            raise ValueError(f"body_model must be one of {BODY_MODELS}, got {self.body_model!r}")
        for name in SWITCHES:
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} is a switch: True or False, got {getattr(self, name)!r}")
        return self


def steps_of(period: float, dt: float, name: str = "period") -> int:
    """`period` in steps of `dt`; ValueError unless it is a whole number (>= 1) of steps."""
    n = period / dt
    k = int(math.floor(n + 0.5))
    if k < 1 or abs(n - k) > 1e-6:
        raise ValueError(f"{name} = {period:g} s is not a whole number of steps of dt = {dt:g} s "
                         f"({n:.4g} steps); choose a multiple of dt")
    return k


@struct.dataclass
class ModelParams:
    """Dynamic model parameters (SI units: metres, seconds, radians).

    Attributes:
        arena_size: side of the square arena.
        robot_radius: e-puck body radius (7 cm diameter).
        speed: forward speed.
        turn_rate: on-the-spot turning speed (about 160 deg/s).
        ray_angles: proximity-ray directions relative to the heading.
        ray_range: proximity range measured from the robot centre.
        comm_range: broadcast range (70 cm), no occlusion.
        straight_mean: mean of the Exp-distributed straight-motion time.
        rotation_max: upper bound of the U[0, rotation_max) rotation time.
        avoid_offset: half-width of the U[-a, a] offset of the avoidance turn.
        avoid_tolerance: avoidance ends within this angle of its target.
        zeta_max: unstuck buffer zeta's start and maximum value.
        explore_mean: mean exploration time (Exp).
        send_mean: T_send; the send time is Exp(mean T_send * rho_hat).
        receive_time: t_receive, the final listening window of dissemination.
        quality_offset: added to the sample count in rho_hat's denominator
            (0 in the paper's simulator, 1 in the ARGoS code).
        wheel_base: distance between the wheels (e-puck: 5.3 cm); a pivot on one wheel
            (SimConfig.vector_avoidance) turns at speed / wheel_base and moves the
            centre at speed / 2.
        avoid_delta: with vector_avoidance, the length of the mean IR-reading vector
            from which an obstacle ahead is avoided (readings in [0, 1]: 0.1 is one
            central ray reading 0.5, an obstacle half-way into its range).
        avoid_straight_angle: with vector_avoidance, a reading vector within this angle
            of straight ahead and shorter than avoid_delta lets the robot go on (10 deg).
    """

    arena_size: float = 2.0
    robot_radius: float = 0.035
    speed: float = 0.10
    turn_rate: float = math.radians(160.0)
    ray_angles: jnp.ndarray = dataclasses.field(
        default_factory=lambda: jnp.radians(jnp.array([-50.0, -25.0, 0.0, 25.0, 50.0]))
    )
    ray_range: float = 0.08
    comm_range: float = 0.70
    straight_mean: float = 40.0
    rotation_max: float = 4.5
    avoid_offset: float = math.radians(25.0)
    avoid_tolerance: float = math.radians(5.0)
    zeta_max: float = 7.5
    explore_mean: float = 10.0
    send_mean: float = 10.0
    receive_time: float = 3.0
    quality_offset: float = 0.0
    wheel_base: float = 0.053
    avoid_delta: float = 0.1
    avoid_straight_angle: float = math.radians(10.0)


@dataclasses.dataclass(frozen=True)
class Preset:
    """A named pair of static config and dynamic params."""

    name: str
    description: str
    config: SimConfig
    params: ModelParams


def _presets() -> dict[str, Preset]:
    beeground = Preset(
        "beeground",
        "The paper's simulator as released: 20 Hz, overlapping bodies, 8 cm rays "
        "polled every 0.15 s, listening kept on during exploration, 4-entry queue "
        "(a known sender's entry refreshed: the choice matching the paper's numbers).",
        SimConfig(),
        ModelParams(),
    )
    argos = Preset(
        "argos",
        "Values of the original ARGoS study (Valentini et al. 2016): 10 Hz, rigid "
        "contact, 2-entry queue, broadcast every step over 0.8 m, listening only "
        "in the receive window, ground sampled every step, rho_hat denominator from 1, "
        "1.975 m free arena, first-heard senders kept.",
        SimConfig(
            dt=0.1,
            queue_size=2,
            body_model="contact",
            proximity_period=0.1,
            ground_period=0.1,
            broadcast_period=0.1,
            listen_during_exploration=False,
            refresh_known_sender=False,
        ),
        ModelParams(
            arena_size=1.975,
            ray_range=0.10,
            comm_range=0.80,
            quality_offset=1.0,
        ),
    )
    argos_code = Preset(
        "argos-code",
        "The argos preset closer to the original ARGoS code: its obstacle avoidance (IR "
        "vector sum, pivot on one wheel) and its random-walk timers counted down twice per "
        "step (the code's majority-rule ties to a fixed colour are MR's parameter, not the model's); "
        "4 contact-solver passes per step, as pivoting robots push into each other.",
        argos.config.replace(vector_avoidance=True, walk_timers_twice=True, contact_passes=4),
        argos.params,
    )
    return {"paper": dataclasses.replace(beeground, name="paper",
                                          description="Default: " + beeground.description),
            "beeground": beeground, "argos": argos, "argos-code": argos_code}


PRESETS: dict[str, Preset] = _presets()


def get_preset(name: str) -> Preset:
    """The named preset, or one with some of its values changed: "NAME:FIELD=VALUE,...".

    FIELD is any SimConfig or ModelParams field (a switch takes true/false), e.g.
    "paper:listen_during_exploration=false" or "argos:queue_size=4,comm_range=0.7". The
    changed preset keeps the whole spelling as its name, so that it is stored with
    results and setups and rebuilt from them. ValueError, naming the known presets or
    fields, on anything else."""
    base, sep, changes = name.partition(":")
    if base not in PRESETS:
        raise ValueError(f"unknown preset {base!r}; known presets: {', '.join(PRESETS)}")
    preset = PRESETS[base]
    if not sep:
        return preset
    config, params = {}, {}
    for item in changes.split(","):
        field, eq, text = item.partition("=")
        field = field.strip()
        if not eq or not field:
            raise ValueError(f"preset {name!r}: a change is FIELD=VALUE, got {item!r}")
        if field in _CONFIG_FIELDS:
            config[field] = _field_value(field, text.strip(), getattr(preset.config, field))
        elif field in _PARAM_FIELDS:
            params[field] = _field_value(field, text.strip(), getattr(preset.params, field))
        else:
            raise ValueError(f"preset {name!r}: unknown field {field!r}; known: "
                             f"{', '.join(sorted(_CONFIG_FIELDS | _PARAM_FIELDS))}")
    changed = ", ".join(f"{k} = {v}" for k, v in {**config, **params}.items())
    return Preset(name, f"{preset.description} Changed: {changed}.",
                  preset.config.replace(**config), preset.params.replace(**params))


_CONFIG_FIELDS = frozenset(f.name for f in dataclasses.fields(SimConfig))
_PARAM_FIELDS = frozenset(f.name for f in dataclasses.fields(ModelParams))


def _field_value(field: str, text: str, current):
    """A preset change's value, of the type of the field's current value."""
    try:
        if isinstance(current, bool):
            if text.lower() not in ("true", "false", "on", "off", "1", "0"):
                raise ValueError
            return text.lower() in ("true", "on", "1")
        if isinstance(current, int):
            return int(text)
        if isinstance(current, str):
            return text
        if hasattr(current, "shape") and current.shape:
            return jnp.asarray([float(x) for x in text.split(";")], dtype=current.dtype)
        return float(text)
    except ValueError:
        kind = "true or false" if isinstance(current, bool) else type(current).__name__
        raise ValueError(f"preset field {field} takes {kind}, got {text!r}") from None


def preset_flag(text: str) -> str:
    """argparse type of --preset: a preset name, changes included, checked (get_preset)."""
    import argparse
    try:
        get_preset(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


PRESET_HELP = (", ".join(PRESETS) + ", or one with values changed, "
               "e.g. paper:listen_during_exploration=false")


def validate_difficulty(rho: float) -> float:
    """Check that a task difficulty rho* lies in (0, 1]; return it as float."""
    rho = float(rho)
    if not (0.0 < rho <= 1.0) or math.isnan(rho):
        raise ValueError(f"task difficulty rho* must lie in (0, 1], got {rho}")
    return rho


def validate_duration(duration: float) -> float:
    """Check that a duration in seconds is positive and finite; return it as float."""
    duration = float(duration)
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be positive and finite, got {duration}")
    return duration


# The model every result written before results stored their model was computed with
# differs from the current presets in these fields only (the refresh default changed
# without a record).
LEGACY_MODEL_CHANGES = {"refresh_known_sender": False}


# Fields of earlier records that said how the kernel computed, never what: the neighbour
# search, which is the spatial layer's setting (cdmjax/swarm/spatial.py, Execution.spatial).
# Not part of the model, so results and caches are shared with and without them.
COMPUTATION_FIELDS = ("neighbours", "neighbour_slots", "neighbour_skin", "neighbour_capacity", "comm_capacity",
                      "comm_slots", "neighbour_cells", "neighbour_cell_capacity", "comm_cells",
                      "comm_cell_capacity")


def model_record(preset: Preset) -> dict:
    """Every SimConfig and ModelParams value of a preset (but COMPUTATION_FIELDS),
    JSON-ready (arrays as lists).

    Stored with results and checkpoints so that a change of model (a default, a
    preset) is caught on reuse instead of silently mixing two models."""
    out = {}
    for obj in (preset.config, preset.params):
        for f in dataclasses.fields(obj):
            if f.name in COMPUTATION_FIELDS:
                continue
            v = getattr(obj, f.name)
            out[f.name] = [float(x) for x in jnp.ravel(v)] if hasattr(v, "shape") else v
    return out


# Model fields added after the digests began naming stored caches, each with the value
# that is the model before it: a record without the field means that value, and the
# digest leaves the field out at that value, so every cache of such a model keeps its name.
ADDED_FIELDS = {"decision_window": 0}


def model_digest(preset: Preset) -> str:
    """8 hex digits naming a preset's whole model (its model_record), for cache keys."""
    record = {k: v for k, v in model_record(preset).items() if not (k in ADDED_FIELDS and v == ADDED_FIELDS[k])}
    rec = json.dumps(record, sort_keys=True)
    return hashlib.sha256(rec.encode()).hexdigest()[:8]


def same_model(saved: dict | None, preset: Preset) -> bool:
    """Whether a stored model record describes `preset`'s model.

    A record without a field predates it and was computed with the field's current
    value (fields are added only with defaults that reproduce the old behaviour);
    no record at all (results from before records existed) means LEGACY_MODEL_CHANGES."""
    now = model_record(preset)
    saved = dict(LEGACY_MODEL_CHANGES) if saved is None else saved
    saved = {**ADDED_FIELDS, **{k: v for k, v in saved.items() if k not in COMPUTATION_FIELDS}}  # older records hold some
    return {**now, **saved} == now


def resized(preset: Preset, n_robots: int, fixed_arena: bool = False) -> Preset:
    """`preset` with another swarm size, the arena grown (or shrunk) at the preset's tile
    size to keep its robot density (tiles per side rounded), or kept with `fixed_arena`."""
    g0, n0 = preset.config.grid_tiles, preset.config.n_robots
    g = g0 if fixed_arena else max(1, int(round(g0 * math.sqrt(n_robots / n0))))
    return override(preset, n_robots=n_robots, grid_tiles=g, arena_size=float(preset.params.arena_size) * g / g0)


def override(preset: Preset, **changes) -> Preset:
    """A copy of `preset` with fields of its SimConfig or ModelParams replaced by name."""
    cfg_fields = {f.name for f in dataclasses.fields(SimConfig)}
    par_fields = {f.name for f in dataclasses.fields(ModelParams)}
    cfg = {k: v for k, v in changes.items() if k in cfg_fields}
    par = {k: v for k, v in changes.items() if k in par_fields}
    unknown = set(changes) - cfg_fields - par_fields
    if unknown & set(COMPUTATION_FIELDS):
        raise ValueError(f"{sorted(unknown & set(COMPUTATION_FIELDS))}: the neighbour search is a computation setting, "
                         "not a model field: pass execution=Execution(spatial=Spatial(...)) (cdmjax.swarm.spatial), "
                         "or --neighbours to the commands that take it")
    if unknown:
        raise ValueError(f"unknown model field(s) {sorted(unknown)}")
    name = preset.name + "".join(f"+{k}={v}" for k, v in changes.items())
    return Preset(name, preset.description, preset.config.replace(**cfg), preset.params.replace(**par))
