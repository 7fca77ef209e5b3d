"""See one benchmark run: a self-contained HTML animation of tiles, robots and opinions.

    python -m experiments.replay --mechanism hc2 --difficulty 0.52 --dominant White --seed 3 --out run.html
    python -m experiments.replay --evolved docs/results/evolution --mechanism evo3 --difficulty 0.82 --out evo3.html

`--seed` is the benchmark's seed and `--setting` the run's index in its cell (default 0):
together they fix the setting and the run's key, so the replayed run is run `--setting`
of `python -m experiments.benchmark --seed S` in that cell (same consensus time, tested).
An evolved network is named as that benchmark names it: with the benchmark's --evolved
flags (repeated for several evolutions), --mechanism evo3, or s1-evo3 for the network of
run 3 of the evolution of seed 1.
The file needs no network: the data and the player (a canvas, a time slider, play/pause,
the share of White opinions over time) are inline. Robots are drawn as discs filled with
their opinion's colour on the tile floor (light grey: White tiles, dark grey: Black
tiles), a line showing their heading.
"""

from __future__ import annotations

import cdmjax.commands  # noqa: F401  (one device per CPU core)

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np

from cdmjax.commands._flags import HelpFormatter, add_evolved, add_import, evolved_networks, import_modules, renamed
from cdmjax import benchmark, io, mechanisms
from cdmjax.config import PRESET_HELP, preset_flag, validate_difficulty
from cdmjax.evolution.individuals import is_network
from cdmjax.mechanisms import networks
from cdmjax.swarm import simulator
from cdmjax.swarm.arena import COLOURS


def replay_data(mechanism, rho: float, dominant: str, protocol: benchmark.Protocol, setting: int,
                mech_params=None, stride: int = 10) -> dict:
    """The run `setting` of the benchmark cell (rho, dominant) under `protocol`, every
    `stride`-th step: positions, headings, opinions, the floor and the run's outcome."""
    settings, keys = benchmark.cell_settings(dataclasses.replace(protocol, settings=setting + 1), rho, dominant)
    one = jax.tree_util.tree_map(lambda x: x[setting], settings)
    c, p = protocol.config, protocol.params
    trace, res = simulator.trajectory(mechanism, one, keys[setting], c, p, protocol.duration, mech_params=mech_params)
    pos, head, op = (np.asarray(x)[stride - 1::stride] for x in (trace.position, trace.heading, trace.opinion))
    t = (np.arange(len(op)) + 1) * stride * c.dt
    f = lambda x: None if not np.isfinite(x) else round(float(x), 2)  # noqa: E731
    return dict(
        mechanism=mechanism.name, rho=rho, dominant=dominant, seed=protocol.seed, setting=setting,
        preset=protocol.preset.name, dt=c.dt, stride=stride, arena=float(p.arena_size),
        radius=float(p.robot_radius), tiles=np.asarray(one.pattern).astype(int).tolist(),
        time=np.round(t, 2).tolist(), x=np.round(pos[..., 0], 3).tolist(), y=np.round(pos[..., 1], 3).tolist(),  # mm
        heading=np.round(head, 2).tolist(), opinion=op.astype(int).tolist(),
        white_share=np.round(op.mean(axis=1), 3).tolist(),
        consensus_time=f(res.consensus_time), consensus_opinion=int(res.consensus_opinion),
        correct_time=f(res.correct_time), exit=bool(res.exit))


PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>cdmjax replay</title>
<style>
body { font-family: sans-serif; margin: 16px; color: #222; }
#row { display: flex; gap: 18px; align-items: flex-start; flex-wrap: wrap; }
canvas { border: 1px solid #888; }
#controls { margin: 10px 0; display: flex; gap: 10px; align-items: center; }
#slider { width: 420px; }
</style></head>
<body>
<h3 id="head"></h3>
<div id="row"><canvas id="arena" width="520" height="520"></canvas>
<div><canvas id="share" width="460" height="220"></canvas><p id="info"></p></div></div>
<div id="controls"><button id="play">play</button>
<input id="slider" type="range" min="0" value="0"><span id="clock"></span></div>
<script id="data" type="application/json">__DATA__</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("data").textContent);
const T = D.time.length, N = D.x[0].length, G = D.tiles.length;
const arena = document.getElementById("arena"), ctx = arena.getContext("2d");
const share = document.getElementById("share"), sctx = share.getContext("2d");
const slider = document.getElementById("slider"), clock = document.getElementById("clock");
slider.max = T - 1;
let frame = 0, playing = false, rendered = 0;
const fmt = v => v === null ? "none" : v.toFixed(1) + " s";
document.getElementById("head").textContent =
  `${D.mechanism}, rho* = ${D.rho}, ${D.dominant} dominant, preset ${D.preset}, seed ${D.seed}, run ${D.setting}`;
document.getElementById("info").textContent =
  `first consensus ${fmt(D.consensus_time)} (${D.consensus_opinion === 1 ? "White" : D.consensus_opinion === 0 ? "Black" : "-"}),` +
  ` correct consensus ${fmt(D.correct_time)}; exit ${D.exit ? "yes" : "no"}`;
function draw(k) {
  const s = arena.width / D.arena, tile = arena.width / G;
  for (let i = 0; i < G; i++) for (let j = 0; j < G; j++) {
    ctx.fillStyle = D.tiles[i][j] ? "#d8d8d8" : "#5a5a5a";  // tile (i, j): x index i, y index j
    ctx.fillRect(i * tile, arena.height - (j + 1) * tile, tile, tile);
  }
  for (let r = 0; r < N; r++) {
    const x = D.x[k][r] * s, y = arena.height - D.y[k][r] * s, h = D.heading[k][r], rad = D.radius * s;
    ctx.beginPath(); ctx.arc(x, y, rad, 0, 2 * Math.PI);
    ctx.fillStyle = D.opinion[k][r] ? "#ffffff" : "#000000"; ctx.fill();
    ctx.lineWidth = 2; ctx.strokeStyle = D.opinion[k][r] ? "#000000" : "#ffffff"; ctx.stroke();
    ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x + 1.6 * rad * Math.cos(h), y - 1.6 * rad * Math.sin(h));
    ctx.strokeStyle = "#e0301e"; ctx.stroke();
  }
  const w = share.width, ht = share.height, pad = 28;
  sctx.clearRect(0, 0, w, ht); sctx.strokeStyle = "#999"; sctx.lineWidth = 1;
  sctx.strokeRect(pad, 8, w - pad - 8, ht - pad - 8);
  sctx.fillStyle = "#222"; sctx.font = "11px sans-serif";
  sctx.fillText("share of White opinions over time", pad + 4, ht - 8); sctx.fillText("1", 12, 14);
  sctx.fillText("0", 12, ht - pad);
  sctx.fillText(D.time[T - 1].toFixed(0) + " s", w - 40, ht - 8);
  const px = i => pad + (w - pad - 8) * i / Math.max(T - 1, 1), py = v => 8 + (ht - pad - 8) * (1 - v);
  sctx.beginPath(); sctx.strokeStyle = "#1f5fbf"; sctx.lineWidth = 1.5;
  for (let i = 0; i < T; i++) { if (i) sctx.lineTo(px(i), py(D.white_share[i])); else sctx.moveTo(px(i), py(D.white_share[i])); }
  sctx.stroke();
  sctx.beginPath(); sctx.strokeStyle = "#e0301e"; sctx.moveTo(px(k), 8); sctx.lineTo(px(k), ht - pad); sctx.stroke();
  clock.textContent = `t = ${D.time[k].toFixed(1)} s, White ${(100 * D.white_share[k]).toFixed(0)} %`;
  slider.value = k; frame = k; rendered++;
  document.body.dataset.framesRendered = rendered;
}
slider.addEventListener("input", () => draw(parseInt(slider.value)));
document.getElementById("play").addEventListener("click", () => {
  playing = !playing; document.getElementById("play").textContent = playing ? "pause" : "play";
  if (playing && frame >= T - 1) frame = 0;
});
function tick() { if (playing) { draw(Math.min(frame + 1, T - 1)); if (frame >= T - 1) playing = false; } }
setInterval(tick, 50);
draw(0);
if (location.hash === "#selftest") {  // draw every frame once, for the tests
  for (let k = 0; k < T; k++) draw(k);
  const px = ctx.getImageData(0, 0, arena.width, arena.height).data;
  let lit = 0; for (let i = 0; i < px.length; i += 4) if (px[i] > 200) lit++;
  document.body.dataset.selftest = `frames=${T} rendered=${rendered} robots=${N} light_pixels=${lit}`;
}
</script></body></html>
"""


def html(data: dict) -> str:
    """The self-contained page for replay_data's output."""
    return PAGE.replace("__DATA__", json.dumps(data, separators=(",", ":")).replace("</", "<\\/"))


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax replay`."""
    d = benchmark.Protocol
    ap = argparse.ArgumentParser(prog="cdmjax replay", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--mechanism", default="hc2", help=f"a registered rule ({', '.join(mechanisms.names())}), "
                    "or an evolved network with --evolved: evo<k>, or s<seed>-evo<k> for several evolutions")
    add_evolved(ap, "an evolution's folder (or its best_individuals.json) holding the network --mechanism names; "
                    "repeat it as for the benchmark: the networks are then named by replicate (s1-evo3)")
    ap.add_argument("--difficulty", type=float, default=0.52, help="difficulty rho* (default 0.52)")
    renamed(ap, "--rho", "--difficulty", type=float)
    renamed(ap, "--network", "--mechanism")
    ap.add_argument("--dominant", default=COLOURS[0], choices=COLOURS, help="the dominant colour")
    ap.add_argument("--seed", type=int, default=d.seed, help=f"the benchmark's seed (default {d.seed})")
    ap.add_argument("--setting", type=int, default=0, help="the run's index in its benchmark cell (default 0)")
    ap.add_argument("--duration", type=float, default=d.duration, help=f"seconds (default {d.duration:g})")
    ap.add_argument("--preset", default=d.preset, type=preset_flag, help="model preset: " + PRESET_HELP)
    ap.add_argument("--stride", type=int, default=10, help="steps per frame (default 10 = 0.5 s)")
    ap.add_argument("--out", default="run.html", help="the HTML file written")
    add_import(ap)
    return ap


def evolved_network(name: str, evolved: list[str]):
    """(network mechanism, genome) of the network `name` of the evolutions `evolved`, named as
    a benchmark of them names it; ValueError otherwise."""
    if not is_network(name):
        raise ValueError(f"with --evolved, --mechanism must name an evolved network (evo<k>), got {name!r}")
    networks = {n.name: n for n in evolved_networks(evolved)}
    if name not in networks:
        raise ValueError(f"{name} is not in {', '.join(evolved)}; the networks there are {', '.join(networks)}")
    return mechanisms.get(networks[name].network), networks[name].genome


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        import_modules(args.imports)
        rho = validate_difficulty(args.difficulty)
        if args.setting < 0 or args.stride < 1:
            raise ValueError("--setting must be >= 0 and --stride >= 1")
        protocol = benchmark.Protocol(duration=args.duration, seed=args.seed, preset=args.preset)
        mech_params = None
        if args.evolved:
            mech, mech_params = evolved_network(args.mechanism, args.evolved)
        else:
            mech = mechanisms.get(args.mechanism)
            if networks.evolvable(mech.name):
                raise ValueError("a network needs its genome: use --evolved PATH --mechanism evo<k>")
        out = Path(args.out)
        if out.is_dir():
            raise ValueError(f"--out {out} is a folder; give a file name")
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    data = replay_data(mech, rho, args.dominant, protocol, args.setting, mech_params, args.stride)
    if args.evolved:
        data["mechanism"] = args.mechanism
    io.atomic_write_text(out, html(data))
    print(f"wrote {out} ({len(data['time'])} frames; first consensus {data['consensus_time']} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
