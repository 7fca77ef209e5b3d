"""Run an experiment command as several JAX processes on this host (jax.distributed).

    python -m experiments.launch --processes 2 benchmark --settings 100 --out results/b2
    python -m experiments.launch --processes 2 evolve --runs 2 --generations 3 --out results/e2

Starts --processes copies of `python -m experiments.<command> ...` with
CDMJAX_COORDINATOR (localhost and a free port), CDMJAX_NUM_PROCESSES and
CDMJAX_PROCESS_ID set; each joins the run before JAX starts (CPU collectives over
gloo, one device per process), the batch is spread over all processes' devices, every
process ends with the whole result, and process 0 alone writes it. Results equal a
single-process run's bit for bit (tests/test_distributed.py). Output of processes other
than 0 goes to --logs (default: discarded). Exit status: the first non-zero one.

Several hosts: set the same three variables on every host (the coordinator is
process 0's host:port, reachable from all; process ids 0..P-1) and start the same
command on each, with an output folder on a file system they share or only on host 0.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
from pathlib import Path

from cdmjax.commands._flags import HelpFormatter


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax launch`."""
    ap = argparse.ArgumentParser(prog="cdmjax launch", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--processes", type=int, default=2, help="processes to start (default 2)")
    ap.add_argument("--port", type=int, default=0, help="coordinator port (default: a free one)")
    ap.add_argument("--logs", default=None, help="folder for the other processes' output (default: discarded)")
    ap.add_argument("command", help="an experiments command: benchmark, evolve, sweep, ...")
    ap.add_argument("args", nargs=argparse.REMAINDER, help="its arguments")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    from cdmjax import cli

    known = sorted((set(cli.USER_COMMANDS) | set(cli.MAINTAINER_COMMANDS)) - {"launch"})
    if args.processes < 1:
        print("error: --processes must be >= 1", file=sys.stderr)
        return 2
    if args.command not in known:
        print(f"error: unknown command {args.command!r}; known: {', '.join(known)}", file=sys.stderr)
        return 2
    port = args.port or free_port()
    logs = Path(args.logs) if args.logs else None
    if logs:
        logs.mkdir(parents=True, exist_ok=True)
    procs = []
    for pid in range(args.processes):
        env = dict(os.environ, CDMJAX_COORDINATOR=f"localhost:{port}", CDMJAX_NUM_PROCESSES=str(args.processes),
                   CDMJAX_PROCESS_ID=str(pid))
        cmd = [sys.executable, "-m", f"cdmjax.commands.{args.command}", *args.args]
        if pid == 0:
            procs.append(subprocess.Popen(cmd, env=env))
        else:
            out = open(logs / f"process{pid}.log", "w") if logs else subprocess.DEVNULL
            procs.append(subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT))
    codes = [p.wait() for p in procs]
    return next((c for c in codes if c), 0)


if __name__ == "__main__":
    sys.exit(main())
