import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import invariants
from cdmjax.swarm import arena, simulator
from cdmjax.config import get_preset


# compiled, as in the soak's kernel: one kernel per configuration instead of an XLA compile per operation
violations = jax.jit(invariants.violations, static_argnums=1)


def _states(preset, n=3):
    s = arena.make_settings(jax.random.PRNGKey(0), n, 0.52, preset.config, preset.params)
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    states, _, _ = simulator.start(keys, s, preset.config, preset.params)
    return states


def test_fresh_states_satisfy_every_invariant(preset):
    bad = violations(_states(preset), preset.config, preset.params)
    assert set(bad) == set(invariants.INVARIANTS)
    assert not any(np.asarray(v).any() for v in bad.values())


def test_each_violation_is_caught_in_its_run(preset):
    st = _states(preset)
    cases = {
        "finite": st.replace(body=st.body.replace(heading=st.body.heading.at[2, 1].set(jnp.nan))),
        "inside_arena": st.replace(body=st.body.replace(position=st.body.position.at[0, 0, 1].set(-0.5))),
        "opinion": st.replace(opinion=st.opinion.at[4, 1].set(2)),
        "queue_count": st.replace(queue=st.queue.replace(count=st.queue.count.at[1, 1].set(-1))),
        "quality_range": st.replace(phase=st.phase.replace(quality=st.phase.quality.at[2, 1].set(1.5))),
        # slot 0 holds sender 5 but the count says the queue is empty
        "queue_slots": st.replace(queue=st.queue.replace(ids=st.queue.ids.at[3, 0, 1].set(5))),
        "unique_senders": st.replace(queue=st.queue.replace(ids=st.queue.ids.at[3, 0, 1].set(5).at[3, 1, 1].set(5),
                                                        count=st.queue.count.at[3, 1].set(2))),
    }
    for name, state in cases.items():
        bad = violations(state, preset.config, preset.params)
        assert np.asarray(bad[name]).tolist() == [False, True, False], name
        others = [k for k, v in bad.items() if k != name and np.asarray(v).any()]
        assert others == [], (name, others)  # each corruption breaks its own invariant only
    self_sender = st.replace(queue=st.queue.replace(ids=st.queue.ids.at[3, 0, 1].set(3),
                                                       count=st.queue.count.at[3, 1].set(1)))
    assert np.asarray(violations(self_sender, preset.config, preset.params)["unique_senders"])[1]


def _grid(st, gap):
    """Every robot on a grid 30 cm apart, then robot 1 at `gap` (centre distance) from robot 0 in run 0."""
    n, b = st.body.position.shape[0], st.body.position.shape[2]
    xy = jnp.stack([0.2 + 0.3 * (jnp.arange(n) % 5), 0.2 + 0.3 * (jnp.arange(n) // 5)], axis=1)
    pos = jnp.broadcast_to(xy[:, :, None], (n, 2, b))
    return st.replace(body=st.body.replace(position=pos.at[1, :, 0].set(pos[0, :, 0] + jnp.array([gap, 0.0]))))


def test_bodies_apart_only_for_the_contact_model():
    argos, paper = get_preset("argos"), get_preset("paper")
    st = _states(argos)
    for gap, flagged in ((0.01, True), (0.07 - 5e-5, True), (0.07 - 5e-6, False), (0.08, False)):
        bad = violations(_grid(st, gap), argos.config, argos.params)["bodies_apart"]
        assert np.asarray(bad).tolist() == [flagged, False, False], gap
    st = _states(paper)  # bodies may overlap by design: not checked
    assert not np.asarray(violations(_grid(st, 0.01), paper.config, paper.params)["bodies_apart"]).any()


@pytest.mark.heavy
def test_a_4000_step_soak_of_three_kinds_of_mechanism_passes(capsys):
    """A rule, the rule whose messages carry qualities and the evolved network, each for
    4000 steps (200 s: each robot decides about ten times) in the paper preset, every
    invariant at every step; the soak's six mechanisms (VM, MR, HC1, HC2, DC, the network)
    soak in every preset with -m slow."""
    import json

    from cdmjax.commands import soak
    kinds = ["vm", "dc", "ann"]
    assert soak.main(["--robot-steps", "1", "--min-per-combination", str(2 * 20 * 4000), "--runs", "2",
                      "--presets", "paper", "--mechanisms", ",".join(kinds)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [r["mechanism"] for r in report["rows"]] == kinds
    assert all(r["robot_steps"] == 2 * 20 * 4000 and r["violations"] == 0 for r in report["rows"])


@pytest.mark.slow
def test_soak_1e8_robot_steps():
    from cdmjax.commands import soak
    assert soak.main([]) == 0
