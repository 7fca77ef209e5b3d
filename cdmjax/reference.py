"""A plain NumPy implementation of the model: the readable reference of `simulator.step`.

Written for clarity (loops over robots, float64), not speed. The tests feed it the
same random numbers as the JAX kernel and compare state after state, and compare
outcome distributions of whole runs; `experiments.throughput` times it.
"""

from __future__ import annotations

import math

import numpy as np

from cdmjax.config import ModelParams, SimConfig

# Motion states (the kernel's encoding, restated so that the reference imports no kernel code).
STRAIGHT, ROTATE, AVOID, UNSTUCK = 0, 1, 2, 3

FIELDS = ("position", "heading", "motion", "straight_left", "rotate_left", "turn_dir", "target", "zeta",
          "detected", "nearest", "opinion", "disseminating", "phase_left", "samples", "matches", "heard_once",
          "quality", "queue_ids", "queue_ops", "queue_quals", "queue_count")


def wrap(a):
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


# --- decision rules (one robot) ---------------------------------------------------------

# Every rule takes (queue, w, l, g, o, u, quals, own): the queue's opinions, the virtual
# sensors, the ground, the own opinion, a uniform, the queue's qualities and the own one.

def rule_hc1(queue, w, l, g, o, u, quals=(), own=0.0):
    return int(0.75 * w + 0.25 * g >= 0.5)


def rule_hc2(queue, w, l, g, o, u, quals=(), own=0.0):
    if not queue:
        return o
    if w >= 0.75:
        return 1
    if w <= 0.25:
        return 0
    return g


def rule_mr(queue, w, l, g, o, u, quals=(), own=0.0):
    white = sum(queue) + o
    black = len(queue) + 1 - white
    return 1 if white > black else 0 if black > white else o


def rule_vm(queue, w, l, g, o, u, quals=(), own=0.0):
    return queue[int(u * len(queue))] if queue else o


def rule_dc(queue, w, l, g, o, u, quals=(), own=0.0):
    if not queue:
        return o
    k = int(u * len(queue))
    return queue[k] if quals[k] > own else o


RULES = {"hc1": rule_hc1, "hc2": rule_hc2, "mr": rule_mr, "vm": rule_vm, "dc": rule_dc}
MODULATED = {"dc": False}  # rules whose dissemination is not modulated by the quality


# --- sensors ------------------------------------------------------------------------------

def proximity(pos, heading, p: ModelParams, vector: bool = False):
    """(detected, nearest ray) of every robot: nearest wall or body along each ray.

    With `vector` (the ARGoS avoidance): (pivot?, pivot direction) from the graded
    readings' mean vector instead."""
    n = len(pos)
    size, r = p.arena_size, p.robot_radius
    angles = np.asarray(p.ray_angles, float)
    detected = np.zeros(n, bool)
    nearest = np.zeros(n, int)
    for i in range(n):
        dists = []
        for a in angles:
            dx, dy = math.cos(heading[i] + a), math.sin(heading[i] + a)
            best = math.inf
            for d, x in ((dx, pos[i, 0]), (dy, pos[i, 1])):  # walls
                if d > 1e-9:
                    best = min(best, (size - x) / d)
                elif d < -1e-9:
                    best = min(best, -x / d)
            for j in range(n):  # other bodies
                if j == i:
                    continue
                cx, cy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
                b = dx * cx + dy * cy
                c2 = cx * cx + cy * cy - r * r
                if c2 < 0:
                    best = 0.0
                elif b > 0 and b * b - c2 >= 0:
                    best = min(best, b - math.sqrt(b * b - c2))
            dists.append(best)
        nearest[i] = int(np.argmin(dists))
        detected[i] = min(dists) <= p.ray_range
        if vector:
            detected[i], nearest[i] = vector_avoidance(dists, angles, p)
    return detected, nearest


def vector_avoidance(dists, angles, p: ModelParams):
    """(pivot?, +1 anticlockwise / -1 clockwise) of one robot from its ray distances."""
    reading = [min(max((p.ray_range - d) / (p.ray_range - p.robot_radius), 0.0), 1.0) for d in dists]
    x = sum(v * math.cos(a) for v, a in zip(reading, angles)) / len(angles)
    y = sum(v * math.sin(a) for v, a in zip(reading, angles)) / len(angles)
    angle = math.atan2(y, x) if (x, y) != (0.0, 0.0) else 0.0
    straight_on = abs(angle) <= p.avoid_straight_angle and math.hypot(x, y) < p.avoid_delta
    return not straight_on, (-1 if angle > 0 else 1)


def ground(pos, pattern, p: ModelParams):
    g = pattern.shape[0]
    tile = p.arena_size / g
    idx = np.clip(np.floor(pos / tile).astype(int), 0, g - 1)
    return pattern[idx[:, 0], idx[:, 1]].astype(int)


# --- one step -----------------------------------------------------------------------------

def timers(s: dict, t: int, g, c: SimConfig, p: ModelParams):
    """The exploration and dissemination timers of one step, in place on `s` (any leading
    shape: one swarm's robots, or runs x robots): ground samples, the phase countdown,
    who has heard once. Returns (exploring, receiving, listening) masks."""
    exploring = ~s["disseminating"].astype(bool)
    if t % c.every(c.ground_period) == 0:
        s["samples"] += exploring
        s["matches"] += exploring & (g == s["opinion"])
    s["phase_left"] -= c.dt
    receiving = s["disseminating"].astype(bool) & (s["phase_left"] <= p.receive_time)
    s["heard_once"] = s["heard_once"].astype(bool) | receiving
    return exploring, receiving, (s["heard_once"] if c.listen_during_exploration else receiving)


def step(s: dict, t: int, pattern, rule, u_motion, u_decision, u_rule, c: SimConfig, p: ModelParams,
         modulated: bool = True) -> dict:
    """One step of one swarm; `s` maps FIELDS to numpy arrays (copied, not modified)."""
    s = {k: np.array(v, dtype=np.float64 if np.asarray(v).dtype.kind == "f" else None) for k, v in s.items()}
    n, dt, q = c.n_robots, c.dt, c.queue_size

    if t % c.every(c.proximity_period) == 0:
        s["detected"], s["nearest"] = proximity(s["position"], s["heading"], p, c.vector_avoidance)

    for i in range(n):
        # motion transitions (at most one per step)
        u = u_motion[i]
        coin, u2 = (1.0, 2 * u - 1) if u >= 0.5 else (-1.0, 2 * u)
        m = s["motion"][i]
        if c.vector_avoidance:  # straight and rotation on their timers; the pivot overrides below
            if m == STRAIGHT and s["straight_left"][i] <= 0:
                s["motion"][i], s["rotate_left"][i], s["turn_dir"][i] = ROTATE, p.rotation_max * u2, coin
            elif m == ROTATE and s["rotate_left"][i] <= 0:
                s["motion"][i], s["straight_left"][i] = STRAIGHT, -p.straight_mean * math.log1p(-u)
        elif m == STRAIGHT and s["detected"][i]:
            s["motion"][i] = AVOID
            ray = 0.0 if c.avoid_from_heading else float(p.ray_angles[s["nearest"][i]])
            s["target"][i] = wrap(s["heading"][i] + ray + math.pi + (2 * u - 1) * p.avoid_offset)
        elif m == STRAIGHT and s["straight_left"][i] <= 0:
            s["motion"][i], s["rotate_left"][i], s["turn_dir"][i] = ROTATE, p.rotation_max * u2, coin
        elif m == ROTATE and s["rotate_left"][i] <= 0:
            s["motion"][i], s["straight_left"][i] = STRAIGHT, -p.straight_mean * math.log1p(-u)
        elif m == AVOID and s["zeta"][i] < 0:
            s["motion"][i], s["turn_dir"][i] = UNSTUCK, coin
        elif m == AVOID and abs(wrap(s["target"][i] - s["heading"][i])) < p.avoid_tolerance:
            s["motion"][i] = STRAIGHT
        elif m == UNSTUCK and not s["detected"][i]:
            s["motion"][i] = STRAIGHT

        # motion action
        m = s["motion"][i]
        turn = p.turn_rate * dt
        pivot = c.vector_avoidance and s["detected"][i]
        if pivot:  # one wheel at speed, the other still
            s["heading"][i] = wrap(s["heading"][i] + s["nearest"][i] * p.speed / p.wheel_base * dt)
        elif m == AVOID:
            s["heading"][i] = wrap(s["heading"][i] + np.clip(wrap(s["target"][i] - s["heading"][i]), -turn, turn))
        elif m in (ROTATE, UNSTUCK):
            s["heading"][i] = wrap(s["heading"][i] + s["turn_dir"][i] * turn)
        if m == STRAIGHT:
            s["zeta"][i] = min(s["zeta"][i] + dt, p.zeta_max)
            s["straight_left"][i] -= 2 * dt if c.walk_timers_twice else dt
        elif m in (ROTATE, AVOID):
            s["zeta"][i] -= dt
            if m == ROTATE:
                s["rotate_left"][i] -= 2 * dt if c.walk_timers_twice else dt
        if m == STRAIGHT or pivot:
            v = p.speed * (0.5 if pivot else 1.0)
            new = s["position"][i] + v * dt * np.array([math.cos(s["heading"][i]), math.sin(s["heading"][i])])
            if c.body_model == "overlap":
                r = p.robot_radius
                if np.all(new >= r) and np.all(new <= p.arena_size - r):
                    s["position"][i] = new
            else:
                s["position"][i] = new
    if c.body_model == "contact":
        for _ in range(c.contact_passes):
            s["position"] = resolve_contacts(s["position"], p)

    g = ground(s["position"], pattern, p)
    exploring, receiving, listening = timers(s, t, g, c, p)

    # broadcast round: new senders in index order into each listener's ring buffer; a sender
    # that was in the queue when the round began is ignored (even if evicted during it), or
    # with refresh_known_sender its entry takes the opinion it sends now
    sending = s["disseminating"].astype(bool)
    if not c.broadcast_while_receiving:
        sending = sending & ~receiving
    if t % c.every(c.broadcast_period) == 0:
        for i in range(n):
            if not listening[i]:
                continue
            known = set(int(x) for x in s["queue_ids"][i, :min(int(s["queue_count"][i]), q)])
            for j in range(n):
                if j == i or not sending[j]:
                    continue
                if np.sum((s["position"][i] - s["position"][j]) ** 2) > p.comm_range ** 2:
                    continue
                if j in known:
                    if c.refresh_known_sender:
                        filled = s["queue_ids"][i, :min(int(s["queue_count"][i]), q)]
                        s["queue_ops"][i, :len(filled)][filled == j] = s["opinion"][j]
                        s["queue_quals"][i, :len(filled)][filled == j] = s["quality"][j]
                    continue
                slot = int(s["queue_count"][i]) % q
                s["queue_ids"][i, slot], s["queue_ops"][i, slot] = j, s["opinion"][j]
                s["queue_quals"][i, slot] = s["quality"][j]
                s["queue_count"][i] += 1

    # decisions, then new phases
    new_opinion = s["opinion"].copy()
    for i in range(n):
        if s["disseminating"][i] and s["phase_left"][i] <= 0:
            size = min(int(s["queue_count"][i]), q)
            queue = [int(x) for x in s["queue_ops"][i, :size]]
            w = sum(queue) / size if size else 0.0
            new_opinion[i] = rule(queue, w, size / q, int(g[i]), int(s["opinion"][i]), u_rule[i],
                                  [float(x) for x in s["queue_quals"][i, :size]], float(s["quality"][i]))
            s["queue_ids"][i], s["queue_ops"][i], s["queue_count"][i] = -1, 0, 0
            s["queue_quals"][i] = 0.0
            s["disseminating"][i] = False
            s["phase_left"][i] = -p.explore_mean * math.log1p(-u_decision[i])
            s["samples"][i] = s["matches"][i] = 0.0
        elif exploring[i] and s["phase_left"][i] <= 0:
            denom = s["samples"][i] + p.quality_offset
            rho_hat = s["matches"][i] / denom if denom > 0 else 0.0
            mean = p.send_mean * rho_hat if modulated else p.send_mean
            s["phase_left"][i] = -mean * math.log1p(-u_decision[i]) + p.receive_time
            s["quality"][i] = rho_hat
            s["disseminating"][i] = True
            s["samples"][i] = s["matches"][i] = 0.0
    s["opinion"] = new_opinion
    return s


def resolve_contacts(pos, p: ModelParams):
    """Each overlapping pair pushed apart by half the overlap along its centre line (all
    pushes from the same positions), then every body clipped inside the walls."""
    n, r = len(pos), p.robot_radius
    new = np.array(pos, float)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            rel = pos[i] - pos[j]
            d = math.sqrt(rel[0] ** 2 + rel[1] ** 2 + 1e-12)
            if d < 2 * r:
                new[i] += 0.5 * (2 * r - d) / d * rel
    return np.clip(new, r, p.arena_size - r)


def run(setting: dict, rule, duration: float, c: SimConfig, p: ModelParams, seed: int = 0,
        stop_early: bool = True, modulated: bool = True) -> dict:
    """A whole run with NumPy's own random numbers: consensus time (s, NaN if none), exit.

    With `stop_early` the run ends at the first correct consensus (both metrics are final)."""
    rng = np.random.default_rng(seed)
    n, q = c.n_robots, c.queue_size
    s = dict(position=np.array(setting["position"], float), heading=np.array(setting["heading"], float),
             motion=np.zeros(n, int), straight_left=-p.straight_mean * np.log1p(-rng.random(n)),
             rotate_left=np.zeros(n), turn_dir=np.ones(n), target=np.zeros(n), zeta=np.full(n, p.zeta_max),
             detected=np.zeros(n, bool), nearest=np.zeros(n, int), opinion=np.array(setting["opinion"], int),
             disseminating=np.zeros(n, bool), phase_left=-p.explore_mean * np.log1p(-rng.random(n)),
             samples=np.zeros(n), matches=np.zeros(n), heard_once=np.zeros(n, bool), quality=np.zeros(n),
             queue_ids=np.full((n, q), -1), queue_ops=np.zeros((n, q), int), queue_quals=np.zeros((n, q)),
             queue_count=np.zeros(n, int))
    pattern = np.asarray(setting["pattern"])
    dominant = int(setting["dominant"])
    consensus, correct = math.nan, math.nan
    for t in range(c.n_steps(duration)):
        s = step(s, t, pattern, rule, rng.random(n), rng.random(n), rng.random(n), c, p, modulated)
        op = s["opinion"]
        if np.all(op == op[0]):
            if math.isnan(consensus):
                consensus = (t + 1) * c.dt
            if op[0] == dominant and math.isnan(correct):
                correct = (t + 1) * c.dt
                if stop_early:
                    break
    return dict(consensus_time=consensus, exit=not math.isnan(correct))
