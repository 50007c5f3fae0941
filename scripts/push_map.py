#!/usr/bin/env python3
"""The push-limit map of a walk on command, with and without stepping to recover (not in CI;
docs/walking.md, "Stepping to recover").

    scripts/push_map.py OUT_DIR [--stack target/release/stack] [--figure docs/figures/push_map.svg]
                                [--high 24] [--jobs 2]

Takes scenarios/walking/command_push_lmpc.toml without its push (0.2 m/s on command, the left
foot's swing, step 5, from 5.605 to 6.405 s), and runs `stack push-limit --scan 1` (0.1 s at the
waist, every impulse from 1 N s to --high) for each direction at 0.1, 0.3 and 0.5 s into that
swing, once with `adjust_steps = true` and once false. A scan, not the bisection: survival is not
monotonic in the impulse (a walk can fall at 12 N s and survive 13). Writes OUT_DIR/push_map.json,
OUT_DIR/push_map.md and the figure: one row per direction, one column per phase, each cell the
impulse up to which every push held without / with stepping, and beneath it the largest held.
"""
import argparse
import concurrent.futures
import json
import pathlib
import subprocess

root = pathlib.Path(__file__).resolve().parent.parent
parser = argparse.ArgumentParser()
parser.add_argument("out")
parser.add_argument("--stack", default=str(root / "target/release/stack"))
parser.add_argument("--figure", default=str(root / "docs/figures/push_map.svg"))
parser.add_argument("--high", type=int, default=24, help="largest impulse scanned [N s]")
parser.add_argument("--jobs", type=int, default=2, help="scans at once")
args = parser.parse_args()
out = pathlib.Path(args.out)
out.mkdir(parents=True, exist_ok=True)

SWING_START = 5.605
PHASES = [0.1, 0.3, 0.5]
DIRECTIONS = ["left", "right", "forward", "backward"]

text = (root / "scenarios/walking/command_push_lmpc.toml").read_text().split("[[push]]")[0]
text = text.replace('plan = "../../plans/', f'plan = "{(root / "plans").as_posix()}/')
scenarios = {}
for adjust in (False, True):
    path = out / f"walk_adjust_{str(adjust).lower()}.toml"
    path.write_text(f"adjust_steps = {str(adjust).lower()}\n" + text)
    scenarios[adjust] = path

def scan(direction, phase, adjust):
    """`stack push-limit --scan 1` of one cell: (every impulse held up to, the largest held) [N s]."""
    report = out / f"{direction}_{phase}_{str(adjust).lower()}.json"
    at = round(SWING_START + phase, 3)
    subprocess.run(
        [args.stack, "push-limit", str(scenarios[adjust]), "--direction", direction, "--at", str(at),
         "--low", "0", "--high", str(args.high), "--scan", "1", "--json", str(report)],
        check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    r = json.loads(report.read_text())
    return r["holds_up_to_ns"], r["largest_survived_ns"], r["fallen_ns"]


cells = [(d, p, a) for d in DIRECTIONS for p in PHASES for a in (False, True)]
with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
    scans = dict(zip(cells, pool.map(lambda c: scan(*c), cells)))
results = []
for direction in DIRECTIONS:
    for phase in PHASES:
        row = {"direction": direction, "phase_s": phase}
        for adjust in (False, True):
            key = "with" if adjust else "without"
            row[key], row[f"{key}_largest"], row[f"{key}_fallen"] = scans[(direction, phase, adjust)]
        results.append(row)
        print(f"{direction:9} {phase:.1f} s: holds up to {row['without']:.0f} / {row['with']:.0f} N s, "
              f"largest {row['without_largest']:.0f} / {row['with_largest']:.0f}", flush=True)

(out / "push_map.json").write_text(json.dumps(results, indent=2))
lines = ["| direction | " + " | ".join(f"{p} s into the swing" for p in PHASES) + " |",
         "|---|" + "---|" * len(PHASES)]
for direction in DIRECTIONS:
    row_cells = [r for r in results if r["direction"] == direction]
    lines.append(f"| {direction} | " + " | ".join(
        f"{c['without']:.0f} / **{c['with']:.0f}** ({c['without_largest']:.0f} / {c['with_largest']:.0f})"
        for c in row_cells) + " |")
(out / "push_map.md").write_text("\n".join(lines) + "\n")

# The figure: cells coloured by the impulse held up to with stepping, the largest held beneath.
cell_w, cell_h, left, top = 150, 56, 110, 70
width, height = left + cell_w * len(PHASES) + 20, top + cell_h * len(DIRECTIONS) + 50
svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" font-family="DejaVu Sans, sans-serif" font-size="13">',
       f'<rect width="{width}" height="{height}" fill="white"/>',
       f'<text x="10" y="22" font-size="15">Every push held up to [N s], in the left foot\'s swing</text>',
       f'<text x="10" y="40" fill="#555">without / with stepping (0.2 m/s, 0.1 s at the waist); beneath, the largest held</text>']
for j, phase in enumerate(PHASES):
    svg.append(f'<text x="{left + j * cell_w + cell_w / 2}" y="{top - 8}" text-anchor="middle">{phase} s in</text>')
for i, direction in enumerate(DIRECTIONS):
    y = top + i * cell_h
    svg.append(f'<text x="{left - 10}" y="{y + cell_h / 2 + 5}" text-anchor="end">{direction}</text>')
    for j, phase in enumerate(PHASES):
        r = next(r for r in results if r["direction"] == direction and r["phase_s"] == phase)
        x = left + j * cell_w
        share = max(0.0, min(1.0, r["with"] / 15.0))
        colour = f"rgb({int(255 - 120 * share)},{int(255 - 40 * share)},{int(255 - 120 * share)})"
        svg.append(f'<rect x="{x}" y="{y}" width="{cell_w}" height="{cell_h}" fill="{colour}" stroke="#888"/>')
        svg.append(f'<text x="{x + cell_w / 2}" y="{y + 24}" text-anchor="middle">{r["without"]:.0f} / <tspan font-weight="bold">{r["with"]:.0f}</tspan></text>')
        svg.append(f'<text x="{x + cell_w / 2}" y="{y + 42}" text-anchor="middle" fill="#555">'
                   f'({r["without_largest"]:.0f} / {r["with_largest"]:.0f})</text>')
svg.append(f'<text x="{left}" y="{height - 16}" fill="#555">right: towards the support foot (the swing cannot cross)</text>')
svg.append("</svg>")
pathlib.Path(args.figure).write_text("\n".join(svg) + "\n")
print(f"wrote {out / 'push_map.md'} and {args.figure}")
