"""The swarm kernel: one pure, jitted step of N robots, batched over independent runs.

Public surface:
    Setting, make_settings, mirror      what a run starts from (arena.py)
    SwarmState, reset, step             one swarm (or a batch, batch axis last)
    simulate                            a batch of runs to their RunResult (traceable:
                                        fitness calls it inside its own jit)
    trajectory                          one run with its per-step Trace
    absorbed                            runs in a consensus no absorbing rule can leave

Modules, bottom up: numerics (the hash, uniforms, sin and cos, pick: a leaf), layout
(array layout, batch axis last); cpu and backend (the operations whose form differs by
backend); rng; arena (patterns, poses, opinions); sensors (proximity rays, ground);
motion (bodies, random walk); messaging (broadcast, the unique-sender FIFO queue);
phases (exploration and dissemination); neighbours and spatial (cell lists; the spatial
layer, all pairs or cell lists, behind one interface); simulator (state, step, rollouts);
devices (the batch over CPU cores or GPUs, the execution config).

The names above are loaded on first use, so that importing `cdmjax.swarm.devices`
(which the commands do to split the CPU into devices before JAX starts) does not
start JAX's backend.
"""

import importlib

_PUBLIC = {"Setting": "arena", "make_settings": "arena", "mirror": "arena", "SwarmState": "simulator",
           "RunResult": "simulator", "Trace": "simulator", "reset": "simulator", "step": "simulator",
           "simulate": "simulator", "trajectory": "simulator", "absorbed": "simulator"}

__all__ = list(_PUBLIC)


def __getattr__(name):
    if name in _PUBLIC:
        return getattr(importlib.import_module(f"cdmjax.swarm.{_PUBLIC[name]}"), name)
    raise AttributeError(f"module 'cdmjax.swarm' has no attribute {name!r}")
