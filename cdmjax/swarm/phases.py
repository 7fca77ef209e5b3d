"""The decision strategy's phase machine: exploration, then dissemination, then a decision.

A robot explores for Exp(explore_mean) seconds, sampling the ground every ground
period; it then disseminates for Exp(send_mean * rho_hat) + receive_time seconds, its
quality estimate rho_hat modulating how long it advertises its opinion; the final
receive_time seconds are its receive window. At the end of dissemination it decides
(the mechanism, in the simulator) and explores again.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from cdmjax.config import ModelParams, SimConfig
from cdmjax.swarm.rng import exponential


@struct.dataclass
class Phase:
    """Every robot's place in the phase machine, (N, *batch) each.

    Attributes:
        disseminating: False while exploring, True while disseminating.
        phase_left: time left in the current phase.
        samples, matches: ground samples this exploration and those equal to the opinion.
        heard_once: has entered a receive window (listening stays on after that when
            config.listen_during_exploration is set).
        quality: the quality estimate rho_hat of the last finished exploration (0
            before the first): what the robot's messages carry and what it compares.
    """

    disseminating: jnp.ndarray
    phase_left: jnp.ndarray
    samples: jnp.ndarray
    matches: jnp.ndarray
    heard_once: jnp.ndarray
    quality: jnp.ndarray


@struct.dataclass
class Roles:
    """What each robot does in this step, (N, *batch) bool each.

    Attributes:
        sender: broadcasts its opinion (if this is a broadcast step).
        listener: stores what it receives.
        deciding: ends its dissemination now: applies its mechanism.
        ending: ends its exploration now: starts disseminating.
        sampling: takes a ground sample now (exploring, at a ground period).
    """

    sender: jnp.ndarray
    listener: jnp.ndarray
    deciding: jnp.ndarray
    ending: jnp.ndarray
    sampling: jnp.ndarray


def start(u: jnp.ndarray, params: ModelParams) -> Phase:
    """Every robot exploring for Exp(explore_mean) seconds (u: (N,) uniforms)."""
    zeros = jnp.zeros(u.shape, jnp.float32)
    return Phase(jnp.zeros(u.shape, bool), exponential(u, params.explore_mean), zeros, zeros,
                 jnp.zeros(u.shape, bool), zeros)


def advance(phase: Phase, opinion, ground, sample_now, params: ModelParams, config: SimConfig) -> tuple[Phase, Roles]:
    """Count down one step, take this step's ground sample (exploring robots, when
    `sample_now`), and say who sends, listens, decides and stops exploring."""
    exploring = ~phase.disseminating
    sample = exploring & sample_now
    samples = phase.samples + sample
    matches = phase.matches + (sample & (ground == opinion))
    phase_left = phase.phase_left - config.dt
    receiving = phase.disseminating & (phase_left <= params.receive_time)
    heard_once = phase.heard_once | receiving
    listener = heard_once if config.listen_during_exploration else receiving
    sender = phase.disseminating if config.broadcast_while_receiving else phase.disseminating & ~receiving
    roles = Roles(sender=sender, listener=listener, deciding=phase.disseminating & (phase_left <= 0),
                  ending=exploring & (phase_left <= 0), sampling=sample)
    return phase.replace(phase_left=phase_left, samples=samples, matches=matches, heard_once=heard_once), roles


def restart(phase: Phase, roles: Roles, u, params: ModelParams, modulated: bool = True) -> Phase:
    """New phases where one ended: a dissemination of Exp(send_mean * rho_hat) +
    receive_time after an exploration (rho_hat from its samples; Exp(send_mean) when not
    `modulated`, static), an exploration of Exp(explore_mean) after a decision. `u`
    (N, *batch): the robots' decision uniforms."""
    ending, deciding = roles.ending, roles.deciding
    denominator = phase.samples + params.quality_offset
    rho_hat = jnp.where(denominator > 0, phase.matches / jnp.maximum(denominator, 1e-9), 0.0)
    send = exponential(u, params.send_mean * rho_hat if modulated else params.send_mean)
    explore = exponential(u, params.explore_mean)
    phase_left = jnp.where(ending, send + params.receive_time, jnp.where(deciding, explore, phase.phase_left))
    restarted = ending | deciding
    return phase.replace(
        disseminating=jnp.where(ending, True, jnp.where(deciding, False, phase.disseminating)),
        phase_left=phase_left,
        samples=jnp.where(restarted, 0.0, phase.samples),
        matches=jnp.where(restarted, 0.0, phase.matches),
        quality=jnp.where(ending, rho_hat, phase.quality).astype(phase.quality.dtype),
    )
