"""The ARGoS presets with the original ARGoS code's list of heard opinions
(docs/fidelity.md, "VM against the original code"), one cell per line of JSON:

    python docs/results/fidelity/argos_original_list.py PRESET MODE SETTINGS KEEP RHOS MECHANISMS

MODE: base (the preset as it is), list (a queue with room for every sender, 19 entries,
whose decision reads only its KEEP newest entries: `messaging.view(queue, keep=KEEP)`)
or first (the same queue, the decision reading its KEEP oldest entries: a diagnostic).
MR in an argos-code preset sends ties to the dominant colour (White), as the fidelity
variant argos-code does. The decision's view is replaced for the whole process (the
model's switch for the list, SimConfig.decision_window, gives the same runs; the script
keeps the replacement for its `first` diagnostic).
"""
import functools
import json
import sys
import time

import jax.numpy as jnp
import numpy as np

from cdmjax import benchmark, mechanisms, metrics
from cdmjax.config import get_preset
from cdmjax.swarm import messaging
from cdmjax.swarm.arena import WHITE_OPINION

preset, mode, settings = sys.argv[1], sys.argv[2], int(sys.argv[3])
keep = int(sys.argv[4]) if len(sys.argv) > 4 else 2
rhos = [float(x) for x in (sys.argv[5].split(",") if len(sys.argv) > 5 else ["0.25"])]
mechs = sys.argv[6].split(",") if len(sys.argv) > 6 else ["vm", "mr"]


def view_first(queue):
    """The KEEP oldest entries (the senders in range when listening began)."""
    q, nb = queue.ids.shape[1], queue.ids.ndim - 2
    size = jnp.minimum(queue.count, keep)
    kept = jnp.arange(q).reshape((1, q) + (1,) * nb) < size[:, None]
    return jnp.where(kept, queue.ops, 0), jnp.where(kept, queue.quals, 0.0).astype(queue.quals.dtype), size


if mode in ("list", "first"):
    messaging.view = functools.partial(messaging.view, keep=keep) if mode == "list" else view_first
    preset = preset + ("," if ":" in preset else ":") + "queue_size=19"
protocol = benchmark.Protocol(settings=settings, preset=get_preset(preset))
for rho in rhos:
    for mech in mechs:
        t0 = time.time()
        mp = np.int32(WHITE_OPINION) if mech == "mr" and "argos-code" in preset else None
        res = benchmark.run_cell(mechanisms.get(mech), rho, "White", protocol, mech_params=mp, batch_size=settings)
        t = np.asarray(res["consensus_time"], float)
        reached = ~np.isnan(t)
        s = metrics.summarize(res["consensus_time"], res["exit"])
        e, n = s["exit_probability"], t.size
        print(json.dumps(dict(preset=preset, mode=mode, keep=keep, rho=rho, mech=mech, settings=n,
                              T=round(s["mean_consensus_time"], 2),
                              se_T=round(float(np.std(t[reached], ddof=1) / np.sqrt(reached.sum())), 2),
                              sd_T=round(s["std_consensus_time"], 2), E=round(e, 4),
                              se_E=round(float(np.sqrt(e * (1 - e) / n)), 4), secs=round(time.time() - t0))),
              flush=True)
