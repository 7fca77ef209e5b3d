"""The commands (`cdmjax NAME`, `python -m cdmjax.commands.NAME`, and from a checkout
`python -m experiments.NAME`): the command boundary.

Importing this package reads the execution environment once: it splits a CPU host into
one XLA device per core before JAX starts (cdmjax.swarm.devices.use_host_cores;
CDMJAX_HOST_DEVICES=1 keeps a single device), and makes the Execution that CDMJAX_BLOCK,
CDMJAX_POLICY and CDMJAX_COMPACT ask for the process's default (Execution.from_env).
Results do not depend on them (CDMJAX_COMPACT gives early-stopped runs their own steps). With
CDMJAX_NUM_PROCESSES > 1 (and CDMJAX_COORDINATOR, CDMJAX_PROCESS_ID) it first joins a
multi-process run (devices.init_distributed_from_env; `python -m experiments.launch`
starts one on this host); process 0 alone writes the results.
"""

import sys

from cdmjax.swarm.devices import Execution, init_distributed_from_env, set_default_execution, use_host_cores

try:
    if init_distributed_from_env():  # several processes: one device each, no host split
        import jax

        print(f"process {jax.process_index()} of {jax.process_count()}: {jax.local_device_count()} local "
              f"device(s), {jax.device_count()} in all", file=sys.stderr, flush=True)
    else:
        use_host_cores()
    set_default_execution(Execution.from_env())
except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    sys.exit(2)
