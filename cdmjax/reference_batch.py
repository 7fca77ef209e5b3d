"""The NumPy reference of the model, vectorised over runs: whole runs from its own draws.

`reference.py` is the model robot by robot (loops, float64), fed the kernel's random
numbers step by step. This module is the same model with every (run, robot) array at
once, so that hundreds of whole runs fit in a test: `draw_settings` draws floors, poses
and opinions with NumPy by the model's distributions (not the kernel's code or keys),
`step` advances B swarms (equal to `reference.step` swarm by swarm, tested), and `run`
gives each run's consensus time and exit. It covers the paper's avoidance and overlapping
bodies (the paper, beeground and argos presets' model without `vector_avoidance` or
`contact` bodies, which the robot-by-robot reference covers) and the rules hc1, hc2, mr,
vm and dc.

It imports nothing from `reference.py`: its sensors, motion, phase clocks, broadcast
round and rules are written here from the model's definition, so that a slip in one
reference is not repeated in the other and the step-by-step test between the two can
see it (the motion codes below are the kernel's encoding, restated so that states
compare).
"""

from __future__ import annotations

import math

import numpy as np

from cdmjax.config import ModelParams, SimConfig

STRAIGHT, ROTATE, AVOID, UNSTUCK = 0, 1, 2, 3  # motion states, the kernel's codes
UNMODULATED = frozenset({"dc"})  # rules that disseminate Exp(send_mean) + receive_time s, whatever the quality
ABSORBING = frozenset({"vm", "mr", "hc2", "dc"})  # rules that keep o when o and every queued opinion agree

FLOATS = ("position", "heading", "straight_left", "rotate_left", "turn_dir", "target", "zeta", "phase_left",
          "samples", "matches", "quality", "queue_quals")


def wrap(a):
    """Angle in [-pi, pi), elementwise."""
    return np.mod(a + math.pi, 2 * math.pi) - math.pi


def check(c: SimConfig) -> None:
    """ValueError for a model this module does not implement."""
    if c.vector_avoidance or c.body_model != "overlap":
        raise ValueError("reference_batch implements the paper's avoidance with overlapping bodies; "
                         "use cdmjax.reference for vector_avoidance or contact bodies")


# --- decision rules (B runs x N robots) -------------------------------------------------

def decide(rule: str, ops, size, g, o, u, quals, own, queue_max: int):
    """The rule's opinion for every robot: ops, quals (B, N, Q) in slot order, size (B, N)."""
    slots = np.arange(ops.shape[-1])
    filled = slots < size[..., None]
    white = np.sum(ops * filled, axis=-1)
    w = np.where(size > 0, white / np.maximum(size, 1), 0.0)
    empty = size == 0
    if rule == "hc1":
        return (0.75 * w + 0.25 * g >= 0.5).astype(int)
    if rule == "hc2":
        return np.where(empty, o, np.where(w >= 0.75, 1, np.where(w <= 0.25, 0, g)))
    if rule == "mr":
        wh, bl = white + o, size + 1 - (white + o)
        return np.where(wh > bl, 1, np.where(bl > wh, 0, o))
    k = np.minimum((u * size).astype(int), np.maximum(size - 1, 0))[..., None]
    picked = np.take_along_axis(ops, k, axis=-1)[..., 0]
    if rule == "vm":
        return np.where(empty, o, picked)
    if rule == "dc":
        better = np.take_along_axis(quals, k, axis=-1)[..., 0] > own
        return np.where(empty, o, np.where(better, picked, o))
    raise ValueError(f"unknown rule {rule!r}; known: hc1, hc2, mr, vm, dc")


# --- initial settings ----------------------------------------------------------------------

def draw_settings(rng: np.random.Generator, n_runs: int, rho: float, c: SimConfig, p: ModelParams,
                  dominant: int = 1, tries: int = 64) -> dict:
    """n_runs settings: a floor with exactly round(G^2 rho / (1 + rho)) minority tiles
    placed uniformly, robots at uniform positions that overlap none placed before them
    (the first of `tries` candidates that fits), uniform headings, half the robots of
    each opinion; the dominant colour is `dominant` (1 White, 0 Black)."""
    g, n, r = c.grid_tiles, c.n_robots, p.robot_radius
    minority = int(round(g * g * rho / (1.0 + rho)))
    tiles = np.argsort(rng.random((n_runs, g * g)), axis=1) >= minority  # True: the majority colour
    pattern = (tiles if dominant == 1 else ~tiles).reshape(n_runs, g, g)
    pos = np.full((n_runs, n, 2), -10.0)
    for i in range(n):
        cand = rng.uniform(r, p.arena_size - r, (n_runs, tries, 2))
        d2 = np.sum((cand[:, :, None, :] - pos[:, None, :i, :]) ** 2, axis=-1)  # (B, tries, i)
        free = np.all(d2 >= (2 * r) ** 2, axis=-1)
        pos[:, i] = cand[np.arange(n_runs), np.argmax(free, axis=1)]
    heading = rng.uniform(-math.pi, math.pi, (n_runs, n))
    opinion = (np.argsort(rng.random((n_runs, n)), axis=1) < n // 2).astype(int)
    return dict(pattern=pattern, position=pos, heading=heading, opinion=opinion,
                dominant=np.full(n_runs, dominant))


def initial_state(setting: dict, rng: np.random.Generator, c: SimConfig, p: ModelParams) -> dict:
    """Every robot moving straight for Exp(straight_mean) s and exploring for Exp(explore_mean) s."""
    b, n, q = *setting["heading"].shape, c.queue_size
    zeros = np.zeros((b, n))
    return dict(position=np.array(setting["position"], float), heading=np.array(setting["heading"], float),
                motion=np.zeros((b, n), int), straight_left=-p.straight_mean * np.log1p(-rng.random((b, n))),
                rotate_left=zeros.copy(), turn_dir=np.ones((b, n)), target=zeros.copy(),
                zeta=np.full((b, n), p.zeta_max), detected=np.zeros((b, n), bool), nearest=np.zeros((b, n), int),
                opinion=np.array(setting["opinion"], int), disseminating=np.zeros((b, n), bool),
                phase_left=-p.explore_mean * np.log1p(-rng.random((b, n))), samples=zeros.copy(),
                matches=zeros.copy(), heard_once=np.zeros((b, n), bool), quality=zeros.copy(),
                queue_ids=np.full((b, n, q), -1), queue_ops=np.zeros((b, n, q), int),
                queue_quals=np.zeros((b, n, q)), queue_count=np.zeros((b, n), int))


# --- sensors -------------------------------------------------------------------------------

def proximity(pos, heading, p: ModelParams):
    """(detected, nearest ray) of every robot: the nearest wall or body along each ray.

    Bodies whose centre is farther than ray_range + robot_radius are left out: every ray's
    hit on one lies beyond the range, so `detected`, and `nearest` wherever a robot
    detects something, are those of all pairs (`nearest` of a robot that detects nothing
    may name another ray; the model never reads it there)."""
    n, size, r = pos.shape[1], p.arena_size, p.robot_radius
    angles = np.asarray(p.ray_angles, float)
    a = heading[..., None] + angles  # (B, N, R)
    dx, dy = np.cos(a), np.sin(a)
    x, y = pos[..., 0:1], pos[..., 1:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        wall_x = np.where(dx > 1e-9, (size - x) / dx, np.where(dx < -1e-9, -x / dx, np.inf))
        wall_y = np.where(dy > 1e-9, (size - y) / dy, np.where(dy < -1e-9, -y / dy, np.inf))
    dists = np.minimum(wall_x, wall_y)
    rel = pos[:, None, :, :] - pos[:, :, None, :]  # (B, i, j, 2): j's centre from i's
    d2 = np.sum(rel ** 2, axis=-1)
    near = (d2 <= (p.ray_range + r) ** 2) & ~np.eye(n, dtype=bool)
    b, i, j = np.nonzero(near)
    if b.size:
        cx, cy = rel[b, i, j, 0:1], rel[b, i, j, 1:2]  # (K, 1)
        bdot = dx[b, i] * cx + dy[b, i] * cy  # (K, R)
        c2 = (d2[b, i, j] - r * r)[:, None]
        disc = bdot * bdot - c2
        hit = np.where((bdot > 0) & (disc >= 0), bdot - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        hit = np.where(c2 < 0, 0.0, hit)
        np.minimum.at(dists, (b, i), hit)
    return dists.min(axis=-1) <= p.ray_range, np.argmin(dists, axis=-1)


def ground(pos, pattern, p: ModelParams):
    g = pattern.shape[1]
    idx = np.clip(np.floor(pos / (p.arena_size / g)).astype(int), 0, g - 1)
    return pattern[np.arange(pos.shape[0])[:, None], idx[..., 0], idx[..., 1]].astype(int)


# --- phase clocks ----------------------------------------------------------------------------

def phase_clocks(s: dict, t: int, g, c: SimConfig, p: ModelParams) -> tuple[dict, np.ndarray, np.ndarray]:
    """This step's ground samples and phase countdown, by the model's definition.

    A robot explores until its phase clock runs out and then disseminates until it runs
    out again. While it explores it reads the ground once every ground period (on the
    global clock), and a reading matches when the tile has the colour of its opinion.
    Every clock runs down by one step. The last receive_time seconds of a dissemination
    phase are its receive window; a robot listens in its receive windows, and with
    listen_during_exploration on from its first one. Returns the updated fields and the
    (receiving, listening) masks; the robots exploring are those not disseminating."""
    disseminating = np.asarray(s["disseminating"], bool)
    read_now = t % c.every(c.ground_period) == 0
    reading = read_now & ~disseminating
    clock = s["phase_left"] - c.dt
    in_window = disseminating & (clock <= p.receive_time)
    entered = np.asarray(s["heard_once"], bool) | in_window
    new = dict(samples=s["samples"] + reading.astype(float),
               matches=s["matches"] + (reading & (g == s["opinion"])).astype(float),
               phase_left=clock, heard_once=entered)
    return new, in_window, (entered if c.listen_during_exploration else in_window)


# --- one step of B swarms --------------------------------------------------------------------

def step(s: dict, t: int, pattern, rule: str, u_motion, u_decision, u_rule, c: SimConfig, p: ModelParams) -> dict:
    """One step of B swarms; `s` maps reference.FIELDS to (B, N[, Q]) arrays (not modified)."""
    s = {k: np.array(v, dtype=float if k in FLOATS else None) for k, v in s.items()}
    dt, q = c.dt, c.queue_size
    if t % c.every(c.proximity_period) == 0:
        s["detected"], s["nearest"] = proximity(s["position"], s["heading"], p)

    # motion transitions (at most one per robot), then the motion's action
    u = u_motion
    coin, u2 = np.where(u >= 0.5, 1.0, -1.0), np.where(u >= 0.5, 2 * u - 1, 2 * u)
    m, det = s["motion"].copy(), s["detected"]
    to_avoid = (m == STRAIGHT) & det
    to_rotate = (m == STRAIGHT) & ~det & (s["straight_left"] <= 0)
    to_straight = (m == ROTATE) & (s["rotate_left"] <= 0)
    to_unstuck = (m == AVOID) & (s["zeta"] < 0)
    aligned = (m == AVOID) & ~to_unstuck & (np.abs(wrap(s["target"] - s["heading"])) < p.avoid_tolerance)
    freed = (m == UNSTUCK) & ~det
    ray = 0.0 if c.avoid_from_heading else np.asarray(p.ray_angles, float)[s["nearest"]]
    s["target"] = np.where(to_avoid, wrap(s["heading"] + ray + math.pi + (2 * u - 1) * p.avoid_offset), s["target"])
    s["rotate_left"] = np.where(to_rotate, p.rotation_max * u2, s["rotate_left"])
    s["turn_dir"] = np.where(to_rotate | to_unstuck, coin, s["turn_dir"])
    s["straight_left"] = np.where(to_straight, -p.straight_mean * np.log1p(-u), s["straight_left"])
    m = np.select([to_avoid, to_rotate, to_straight | aligned | freed, to_unstuck], [AVOID, ROTATE, STRAIGHT, UNSTUCK], m)
    s["motion"] = m
    turn, tick = p.turn_rate * dt, (2 * dt if c.walk_timers_twice else dt)
    h = s["heading"]
    h = np.where(m == AVOID, wrap(h + np.clip(wrap(s["target"] - h), -turn, turn)), h)
    h = np.where((m == ROTATE) | (m == UNSTUCK), wrap(h + s["turn_dir"] * turn), h)
    s["heading"] = h
    straight = m == STRAIGHT
    s["zeta"] = np.where(straight, np.minimum(s["zeta"] + dt, p.zeta_max),
                         np.where((m == ROTATE) | (m == AVOID), s["zeta"] - dt, s["zeta"]))
    s["straight_left"] = np.where(straight, s["straight_left"] - tick, s["straight_left"])
    s["rotate_left"] = np.where(m == ROTATE, s["rotate_left"] - tick, s["rotate_left"])
    new = s["position"] + p.speed * dt * np.stack([np.cos(h), np.sin(h)], axis=-1)
    inside = np.all((new >= p.robot_radius) & (new <= p.arena_size - p.robot_radius), axis=-1)
    s["position"] = np.where((straight & inside)[..., None], new, s["position"])

    g = ground(s["position"], pattern, p)
    exploring = ~np.asarray(s["disseminating"], bool)
    clocks, receiving, listening = phase_clocks(s, t, g, c, p)
    s.update(clocks)

    # broadcast round: senders in index order into each listener's ring buffer
    sending = s["disseminating"].astype(bool)
    if not c.broadcast_while_receiving:
        sending = sending & ~receiving
    if t % c.every(c.broadcast_period) == 0:
        n = s["opinion"].shape[1]
        slots = np.arange(q)
        ids0 = np.where(slots < np.minimum(s["queue_count"], q)[..., None], s["queue_ids"], -1)  # at the round's start
        rel = s["position"][:, :, None, :] - s["position"][:, None, :, :]
        near = np.sum(rel ** 2, axis=-1) <= p.comm_range ** 2  # (B, i, j)
        for j in range(n):
            ok = listening & sending[:, j:j + 1] & near[:, :, j] & (np.arange(n) != j)
            known = np.any(ids0 == j, axis=-1)
            if c.refresh_known_sender:
                filled = slots < np.minimum(s["queue_count"], q)[..., None]
                entry = (ok & known)[..., None] & filled & (s["queue_ids"] == j)
                s["queue_ops"] = np.where(entry, s["opinion"][:, j, None, None], s["queue_ops"])
                s["queue_quals"] = np.where(entry, s["quality"][:, j, None, None], s["queue_quals"])
            put = (ok & ~known)[..., None] & (slots == (s["queue_count"] % q)[..., None])
            s["queue_ids"] = np.where(put, j, s["queue_ids"])
            s["queue_ops"] = np.where(put, s["opinion"][:, j, None, None], s["queue_ops"])
            s["queue_quals"] = np.where(put, s["quality"][:, j, None, None], s["queue_quals"])
            s["queue_count"] = s["queue_count"] + (ok & ~known)

    # decisions, then new phases
    deciding = s["disseminating"].astype(bool) & (s["phase_left"] <= 0)
    starting = exploring & (s["phase_left"] <= 0)
    size = np.minimum(s["queue_count"], q)
    chosen = decide(rule, s["queue_ops"], size, g, s["opinion"], u_rule, s["queue_quals"], s["quality"], q)
    s["opinion"] = np.where(deciding, chosen, s["opinion"])
    denom = s["samples"] + p.quality_offset
    with np.errstate(divide="ignore", invalid="ignore"):
        rho_hat = np.where(denom > 0, s["matches"] / denom, 0.0)
    mean = np.full_like(rho_hat, p.send_mean) if rule in UNMODULATED else p.send_mean * rho_hat
    s["phase_left"] = np.where(deciding, -p.explore_mean * np.log1p(-u_decision),
                               np.where(starting, -mean * np.log1p(-u_decision) + p.receive_time, s["phase_left"]))
    s["quality"] = np.where(starting, rho_hat, s["quality"])
    s["disseminating"] = np.where(deciding, False, np.where(starting, True, s["disseminating"]))
    clear = deciding[..., None]
    s["queue_ids"] = np.where(clear, -1, s["queue_ids"])
    s["queue_ops"] = np.where(clear, 0, s["queue_ops"])
    s["queue_quals"] = np.where(clear, 0.0, s["queue_quals"])
    s["queue_count"] = np.where(deciding, 0, s["queue_count"])
    s["samples"] = np.where(deciding | starting, 0.0, s["samples"])
    s["matches"] = np.where(deciding | starting, 0.0, s["matches"])
    return s


def absorbed(s: dict) -> np.ndarray:
    """Runs (B,) whose robots all hold one opinion and whose filled queue entries all carry
    it: every message held or still to come (senders send their current opinion) is that
    opinion, so a rule of ABSORBING never leaves it."""
    op = s["opinion"]
    held = np.arange(s["queue_ops"].shape[-1]) < np.minimum(s["queue_count"], s["queue_ops"].shape[-1])[..., None]
    queues = np.all(~held | (s["queue_ops"] == op[:, :1, None]), axis=(1, 2))
    return np.all(op == op[:, :1], axis=1) & queues


def run(rule: str, rho: float, n_runs: int, duration: float, c: SimConfig, p: ModelParams, seed: int = 0,
        dominant: int = 1, drop_finished: bool = True) -> dict:
    """n_runs whole runs from this module's own draws (settings, initial timers and every
    step's uniforms from NumPy's generator at `seed`): per run the first consensus time
    (s, NaN if none within `duration`) and the exit (a consensus on the dominant colour
    happened within `duration`).

    Every step draws the uniforms of all n_runs runs, so that a run's draws do not depend
    on the others. With `drop_finished` a run leaves the batch once both its outcomes are
    final: it has reached the correct consensus, or (a rule of ABSORBING) it sits in an
    absorbed consensus (`absorbed`); the outcomes are those of every run simulated to
    `duration` (tested), at the cost of the runs still going."""
    check(c)
    rng = np.random.default_rng(seed)
    setting = draw_settings(rng, n_runs, rho, c, p, dominant)
    s = initial_state(setting, rng, c, p)
    shape = s["opinion"].shape
    consensus, correct = np.full(n_runs, np.nan), np.full(n_runs, np.nan)
    going = np.arange(n_runs)  # the runs still simulated, rows of `s`
    for t in range(c.n_steps(duration)):
        u = [rng.random(shape)[going] for _ in range(3)]
        s = step(s, t, setting["pattern"][going], rule, *u, c, p)
        op = s["opinion"]
        agreed = np.all(op == op[:, :1], axis=1)
        now = (t + 1) * c.dt
        consensus[going] = np.where(agreed & np.isnan(consensus[going]), now, consensus[going])
        correct[going] = np.where(agreed & (op[:, 0] == dominant) & np.isnan(correct[going]), now, correct[going])
        if drop_finished:
            finished = ~np.isnan(correct[going])
            if rule in ABSORBING:
                finished |= absorbed(s)
            if finished.any():
                going, s = going[~finished], {k: v[~finished] for k, v in s.items()}
        if going.size == 0:
            break
    return dict(consensus_time=consensus, exit=~np.isnan(correct), setting=setting)
