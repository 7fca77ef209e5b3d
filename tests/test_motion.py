import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax.swarm import backend, cpu, motion, sensors
from cdmjax.config import ModelParams, SimConfig

P, C = ModelParams(), SimConfig()
# The motion model compiled, as in the kernel: one XLA compile per function and shape, not one per operation
_act = jax.jit(lambda *a: motion.act(*a)[:2], static_argnums=3)  # (walk, body); no lists here
_transition = jax.jit(motion.transition, static_argnums=4)
_proximity = jax.jit(sensors.proximity)


def state(n, **kw):
    m = dict(mode=jnp.zeros(n, jnp.int32), straight_left=jnp.full(n, 10.0), rotate_left=jnp.zeros(n),
             turn_dir=jnp.ones(n), target=jnp.zeros(n), zeta=jnp.full(n, 7.5), detected=jnp.zeros(n, bool),
             nearest=jnp.zeros(n, jnp.int32))
    m.update({k: jnp.asarray(v) for k, v in kw.items()})
    return motion.Walk(**m)


def body(pos, head):
    from cdmjax.swarm import numerics
    s, c = numerics.sincos(head)
    return motion.Body(pos, head, s, c)


def act(m, pos, head):
    m, b = _act(m, body(pos, head), P, C)
    return m, b.position, b.heading


def transition(m, u, detected, nearest, head):
    return _transition(m.replace(detected=detected, nearest=nearest), u, head, P, C)


def test_straight_motion_moves_at_speed():
    m = state(1)
    pos, head = jnp.array([[1.0, 1.0]]), jnp.array([0.3])
    m2, pos2, head2 = act(m, pos, head)
    assert np.isclose(float(jnp.linalg.norm(pos2 - pos)), P.speed * C.dt, atol=1e-7)
    assert np.isclose(float(head2[0]), 0.3, atol=1e-6)
    assert np.isclose(float(m2.straight_left[0]), 10.0 - C.dt)


def test_move_that_would_leave_the_arena_is_skipped():
    m = state(1)
    pos = jnp.array([[2.0 - P.robot_radius - 0.001, 1.0]])
    _, pos2, _ = act(m, pos, jnp.array([0.0]))
    np.testing.assert_array_equal(np.asarray(pos2), np.asarray(pos))


def test_wall_ahead_triggers_avoidance_away_from_it():
    pos, head = jnp.array([[2.0 - 0.06, 1.0]]), jnp.array([0.0])  # wall 6 cm ahead
    _, detected, nearest = _proximity(pos, head, P)
    assert bool(detected[0]) and int(nearest[0]) == 2
    m = transition(state(1), jnp.array([0.5]), detected, nearest, head)
    assert int(m.mode[0]) == motion.AVOID
    assert abs(float(motion.wrap_angle(m.target[0] - np.pi))) <= P.avoid_offset + 1e-6
    # turning towards the target, it returns to straight motion within tolerance
    h = head
    for _ in range(40):
        m, pos, h = act(m, pos, h)
        m = transition(m, jnp.array([0.5]), jnp.array([False]), nearest, h)
        if int(m.mode[0]) == motion.STRAIGHT:
            break
    assert int(m.mode[0]) == motion.STRAIGHT
    assert abs(float(motion.wrap_angle(h[0] - np.pi))) < 0.1
    assert np.isclose(float(m.straight_left[0]), 10.0)  # straight time kept


def test_negative_zeta_turns_avoidance_into_unstuck_until_clear():
    m = state(1, mode=[motion.AVOID], zeta=[-0.1], target=[3.0])
    m = transition(m, jnp.array([0.2]), jnp.array([True]), jnp.array([2]), jnp.array([0.0]))
    assert int(m.mode[0]) == motion.UNSTUCK
    m = transition(m, jnp.array([0.2]), jnp.array([True]), jnp.array([2]), jnp.array([0.0]))
    assert int(m.mode[0]) == motion.UNSTUCK
    m = transition(m, jnp.array([0.2]), jnp.array([False]), jnp.array([2]), jnp.array([0.0]))
    assert int(m.mode[0]) == motion.STRAIGHT


def test_zeta_falls_while_rotating_and_recovers_while_straight():
    m = state(1, mode=[motion.ROTATE], rotate_left=[1.0], zeta=[7.5])
    m, _, _ = act(m, jnp.array([[1.0, 1.0]]), jnp.array([0.0]))
    assert np.isclose(float(m.zeta[0]), 7.5 - C.dt)
    m = state(1, zeta=[7.49])
    m, _, _ = act(m, jnp.array([[1.0, 1.0]]), jnp.array([0.0]))
    assert np.isclose(float(m.zeta[0]), 7.5)


def test_rays_see_robots_and_nothing_behind():
    pos = jnp.array([[1.0, 1.0], [1.07, 1.0], [0.9, 1.0]])  # robot 1 ahead at 7 cm, 2 behind
    head = jnp.zeros(3)
    dist, detected, nearest = _proximity(pos, head, P)
    assert np.isclose(float(dist[0, 2]), 0.07 - P.robot_radius, atol=1e-6)
    assert bool(detected[0]) and int(nearest[0]) == 2
    # robot 2 looks along +x too: robot 0 ahead at 10 cm -> surface at 6.5 cm, detected
    assert np.isclose(float(dist[2, 2]), 0.1 - P.robot_radius, atol=1e-6)
    assert bool(detected[2]) and int(nearest[2]) == 2
    # robot 1 looks away from everything (nearest wall is 93 cm ahead)
    assert not bool(detected[1])


def test_ground_sensor_reads_the_tile_under_the_centre():
    pattern = jnp.zeros((20, 20), bool).at[3, 7].set(True)
    pos = jnp.array([[0.35, 0.75], [0.35, 0.85], [0.2999, 0.75]])
    assert sensors.ground(pos, pattern, P).tolist() == [1, 0, 0]


@pytest.mark.parametrize("policy", backend.POLICIES)
def test_ground_sensor_bit_masks_and_gather_agree_with_direct_lookup(policy):
    # the plain form gathers; the CPU's reads bit masks up to 31 tiles a row, gathers beyond
    rng = np.random.default_rng(0)

    def ground(pos, pattern):
        with backend.use(policy, 0):
            return sensors.ground(pos, pattern, P)

    for g in (20, 31, 40):
        pattern = rng.random((g, g, 3)) < 0.5  # three swarms, batch axis last
        pos = rng.uniform(0, P.arena_size, (50, 2, 3)).astype(np.float32)
        pos[0, :, 0] = [0.0, P.arena_size]  # the edges clip into the grid
        got = np.asarray(jax.jit(ground)(jnp.asarray(pos), jnp.asarray(pattern)))
        idx = np.clip(np.floor(pos / (P.arena_size / g)).astype(int), 0, g - 1)
        want = pattern[idx[:, 0], idx[:, 1], np.arange(3)[None, :]]
        np.testing.assert_array_equal(got, want.astype(int))
        assert got.dtype == np.int32


def test_walk_timers_counted_down_twice_halve_the_segments():
    twice = SimConfig(walk_timers_twice=True)
    m, pos = state(1), jnp.array([[1.0, 1.0]])
    m2, _ = _act(m, body(pos, jnp.array([0.0])), P, twice)
    assert np.isclose(float(m2.straight_left[0]), 10.0 - 2 * C.dt)  # straight: 0.1 s of 10 s gone per step
    r = state(1, mode=[motion.ROTATE], rotate_left=[1.0])
    r1, _ = _act(r, body(pos, jnp.array([0.0])), P, C)
    r2, _ = _act(r, body(pos, jnp.array([0.0])), P, twice)
    assert np.isclose(float(r1.rotate_left[0]), 1.0 - C.dt) and np.isclose(float(r2.rotate_left[0]), 1.0 - 2 * C.dt)
    assert np.isclose(float(r2.zeta[0]), float(r1.zeta[0]))  # the unstuck buffer is not a walk timer


VEC = SimConfig(vector_avoidance=True)


def vector_reading(pos, head):
    dist, _, _ = _proximity(jnp.asarray(pos), jnp.asarray(head), P)
    avoid, pivot = sensors.vector_reading(dist, P)
    return bool(avoid[0]), int(pivot[0])


def test_vector_reading_goes_on_towards_a_far_wall_and_avoids_a_near_one():
    # Wall ahead 7 cm from the centre: central ray reads (8 - 7) / 4.5 = 0.22, the 25 deg
    # rays (7 / cos 25 = 7.72 cm) 0.06, the 50 deg rays nothing: the mean vector points
    # straight ahead with length (0.22 + 2 * 0.06 * cos 25) / 5 = 0.067 < 0.1: go on.
    assert vector_reading([[2.0 - 0.07, 1.0]], [0.0])[0] is False
    # 5 cm: 0.67, 0.55 and 0.05: length 0.35: pivot (its direction, for this symmetric
    # reading, is left to the rounding of the two side rays)
    assert vector_reading([[2.0 - 0.05, 1.0]], [0.0])[0] is True
    # nothing in range: a zero vector counts as straight ahead
    assert vector_reading([[1.0, 1.0]], [0.0])[0] is False


def test_vector_reading_pivots_away_from_a_side_obstacle_however_faint():
    # Wall 6 cm to the left (heading +x, wall at y = L): only the +50 deg ray reaches it,
    # at 6 / sin 50 = 7.83 cm, reading 0.04: the vector points 50 deg left, outside the
    # 10 deg cone, so the robot pivots clockwise (-1) although the vector is short.
    assert vector_reading([[1.0, 2.0 - 0.06]], [0.0]) == (True, -1)
    assert vector_reading([[1.0, 0.06]], [0.0]) == (True, 1)  # mirrored: wall on the right


def test_pivot_turns_on_one_wheel_and_the_walk_timers_run_on():
    m = state(1, detected=[True], nearest=[-1], straight_left=[10.0])
    pos, head = jnp.array([[1.0, 1.0]]), jnp.array([0.0])
    m2, b = _act(m, body(pos, head), P, VEC)
    dh = -P.speed / P.wheel_base * C.dt  # 0.1 / 0.053 * 0.05 = 0.094 rad clockwise
    assert np.isclose(float(b.heading[0]), dh, atol=1e-6)
    step = 0.5 * P.speed * C.dt  # the centre moves at half the wheel speed, along the new heading
    np.testing.assert_allclose(np.asarray(b.position[0]), [1.0 + step * np.cos(dh), 1.0 + step * np.sin(dh)], atol=1e-7)
    assert np.isclose(float(m2.straight_left[0]), 10.0 - C.dt)
    # a rotating robot that must avoid pivots too, its rotation timer counted down
    r = state(1, mode=[motion.ROTATE], rotate_left=[1.0], detected=[True], nearest=[1])
    r2, b = _act(r, body(pos, head), P, VEC)
    assert np.isclose(float(b.heading[0]), -dh, atol=1e-6) and np.isclose(float(r2.rotate_left[0]), 1.0 - C.dt)


def test_vector_avoidance_has_no_avoid_state_and_rotates_on_time():
    m = _transition(state(1, detected=[True], nearest=[1]), jnp.array([0.3]), jnp.array([0.0]), P, VEC)
    assert int(m.mode[0]) == motion.STRAIGHT  # the pivot overrides straight motion in act
    m = _transition(state(1, detected=[True], straight_left=[0.0]), jnp.array([0.3]), jnp.array([0.0]), P, VEC)
    assert int(m.mode[0]) == motion.ROTATE and np.isclose(float(m.rotate_left[0]), P.rotation_max * 0.6)


@pytest.mark.parametrize("policy", backend.POLICIES)
def test_wrap_angle_is_the_float_remainder_bit_for_bit(policy):
    rng_ = np.random.default_rng(0)
    pi, two_pi = np.float32(np.pi), np.float32(2 * np.pi)
    edges = []
    for c in (-two_pi - pi, -pi, pi, two_pi - pi, 2 * two_pi - pi, 3 * pi, -3 * pi):  # where the remainder turns
        v = np.float32(c)
        for step in (np.inf, -np.inf):
            w = v
            for _ in range(500):
                w = np.nextafter(w, np.float32(step))
                edges.append(w)
    x = np.concatenate([rng_.uniform(-3 * np.pi, 3 * np.pi, 100_000), edges, [0.0, -0.0]]).astype(np.float32)
    ref = jax.jit(lambda a: (a + jnp.pi) % (2 * jnp.pi) - jnp.pi)
    def wrap_in(a, t):
        with backend.use(policy, t):
            return motion.wrap_angle(a)

    wrap = jax.jit(wrap_in)
    np.testing.assert_array_equal(np.asarray(wrap(x, 0)).view(np.uint32), np.asarray(ref(x)).view(np.uint32))
    far = np.asarray([40.0, -100.0, np.nan], np.float32)  # beyond the CPU's elementwise range: the % path
    np.testing.assert_array_equal(np.asarray(wrap(far, 0)), np.asarray(ref(far)))


def test_ray_angle_picks_the_ray():
    rays = jnp.arange(5, dtype=jnp.int32).reshape(5, 1)
    np.testing.assert_array_equal(np.asarray(motion.ray_angle(P, rays)), np.asarray(P.ray_angles[rays]))


def test_rays_of_the_cpu_forms_are_the_plain_rays():
    """proximity with the CPU's forms (directions and pair offsets stored once, the rays
    traced within reach), as the simulator calls it: the same readings as the plain
    form, bit for bit, where the robots are spread out."""
    r = np.random.default_rng(4)
    n, b = 20, 8
    pos = jnp.asarray(r.uniform(0.05, P.arena_size - 0.05, (n, 2, b)), jnp.float32)
    head = jnp.asarray(r.uniform(-np.pi, np.pi, (n, b)), jnp.float32)
    inline = jax.jit(lambda p, h: sensors.proximity(p, h, P))(pos, head)
    cpu = jax.jit(_proximity_in("cpu", P))(pos, head, jnp.int32(5))
    (d, det, near), (d_c, det_c, near_c) = ([np.asarray(x) for x in r] for r in (inline, cpu))
    np.testing.assert_array_equal(det_c, det)
    np.testing.assert_array_equal(near_c[det], near[det])
    np.testing.assert_array_equal(d_c[d <= P.ray_range], d[d <= P.ray_range])
    assert np.asarray(inline[1]).any()


def _proximity_in(policy, params):
    """sensors.proximity traced with the forms of `policy` active, at step index t."""
    def run(p, h, t):
        with backend.use(policy, t):
            return sensors.proximity(p, h, params)
    return run


def _reach_only_agrees(pos, head, params=P):
    """proximity with the CPU's forms (rays within reach) against the plain form (all
    pairs), jitted as the simulator calls it: the same detections, the same distances
    within ray_range, the same nearest ray where detected, and beyond ray_range where
    all pairs read beyond it."""
    (d_all, det_all, near_all), (d, det, near) = ((np.asarray(x) for x in jax.jit(_proximity_in(pol, params))(
        pos, head, jnp.int32(0))) for pol in ("plain", "cpu"))
    np.testing.assert_array_equal(det, det_all)
    np.testing.assert_array_equal(near[det], near_all[det])
    inside = d_all <= params.ray_range
    np.testing.assert_array_equal(d[inside], d_all[inside])
    assert np.all(d[~inside] > params.ray_range)
    return det_all


def _within_reach_counts(pos, params=P):
    d2 = np.asarray(sensors.pairwise_sq_distance(pos))
    n = pos.shape[0]
    reach = params.ray_range + params.robot_radius
    return ((d2 <= reach**2) & ~np.eye(n, dtype=bool)[:, :, None]).sum(axis=1)  # (N, B)


@pytest.mark.parametrize("n, robots", [(20, (0, 1, 2, 3, 4)), (70, (31, 64, 32, 69, 5))])
def test_rays_traced_within_reach_read_what_all_pairs_read(n, robots):
    """The CPU's rays trace each robot's rays against its 1-3 robots
    within reach: swarms where robots have 0-3 of them, bodies overlapping, against
    walls; at 70 robots (the arena grown to keep the density) over three 32-robot masks,
    with the robots placed by hand on both sides of their boundaries."""
    params = P.replace(arena_size=P.arena_size * np.sqrt(n / 20))
    size, r_ = float(params.arena_size), P.robot_radius
    a, b1, b2, b3, c = robots
    rng = np.random.default_rng(11)
    b = 64
    pos = rng.uniform(r_, size - r_, (n, 2, b))
    pos[b1, :, :8] = pos[a, :, :8] + 0.03  # overlapping bodies: rays start inside another robot
    others = [j for j in range(n) if j not in robots]
    pos[a, :, 8:16] = rng.uniform(0.2, 0.6, (2, 8))  # three around robot a, the others away from them
    pos[others, 0, 8:16] = rng.uniform(1.0, size - 0.1, (len(others), 8))
    pos[b1, :, 8:16] = pos[a, :, 8:16] + np.array([0.06, 0.0])[:, None]
    pos[b2, :, 8:16] = pos[a, :, 8:16] + np.array([0.0, 0.07])[:, None]
    pos[b3, :, 8:16] = pos[a, :, 8:16] + np.array([-0.08, 0.0])[:, None]
    pos[c, :, 8:16] = pos[a, :, 8:16] + np.array([0.0, -0.5])[:, None]
    pos = jnp.asarray(np.clip(pos, r_, size - r_), jnp.float32)
    head = jnp.asarray(rng.uniform(-np.pi, np.pi, (n, b)), jnp.float32)
    counts = _within_reach_counts(pos, params)
    assert counts.max() == cpu.REACH_SLOTS and (counts == 1).any() and (counts == 2).any()
    detected = _reach_only_agrees(pos, head, params)
    assert 0.05 < detected.mean() < 0.5


def test_rays_within_reach_fall_back_to_all_pairs_for_a_crowd():
    """A robot with more robots within reach than REACH_SLOTS (here one more, and the
    slot that would be left out is the robot ahead of it) sends its batch through all
    pairs: the same readings."""
    r = np.random.default_rng(12)
    for n in (20, 40):
        pos = np.stack([r.uniform(0.05, 1.95, (n, 2)) for _ in range(2)], axis=-1)
        pos[5:, 0, 0] = r.uniform(1.3, 1.95, n - 5)  # away from the crowd
        pos[0, :, 0] = 1.0
        pos[1:5, :, 0] = 1.0 + 0.06 * np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])  # around robot 0
        head = r.uniform(-np.pi, np.pi, (n, 2))
        head[0, 0] = np.pi  # facing robot 3
        pos, head = jnp.asarray(pos, jnp.float32), jnp.asarray(head, jnp.float32)
        counts = _within_reach_counts(pos)
        assert counts[0, 0] == cpu.REACH_SLOTS + 1 and np.sort(counts.ravel())[-2] <= cpu.REACH_SLOTS
        _reach_only_agrees(pos, head)
