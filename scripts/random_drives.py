#!/usr/bin/env python3
"""Random drives on command (not in CI; docs/walking.md, "Walking on command").

    scripts/random_drives.py OUT_DIR [--seeds 1-6] [--lateral 0.05] [--robot ROBOT.toml]

Writes one scenario per seed: scenarios/walking/command_drive_lmpc.toml's header (gait, sensors,
latency) with 30 commands, one every 2 s from t = 1 s, each axis drawn from {lower limit, upper
limit, 0, uniform, uniform} over forward [-0.15, 0.3] m/s, sideways [-LATERAL, LATERAL] m/s and
turning [-0.3, 0.3] rad/s, then a stop at 61 s. Run each with `stack run`; a lateral limit above
the robot configuration's needs a configuration that allows it (--robot).
"""
import argparse
import pathlib
import random

root = pathlib.Path(__file__).resolve().parent.parent
parser = argparse.ArgumentParser()
parser.add_argument("out")
parser.add_argument("--seeds", default="1-6")
parser.add_argument("--lateral", type=float, default=0.05)
parser.add_argument("--robot")
args = parser.parse_args()
first, last = (int(x) for x in args.seeds.split("-"))
out = pathlib.Path(args.out)
out.mkdir(parents=True, exist_ok=True)
header = (root / "scenarios/walking/command_drive_lmpc.toml").read_text().split("[[command]]")[0]
plan = (root / "plans/gait_walk.toml").as_posix()
header = header.replace('plan = "../../plans/gait_walk.toml"', f'plan = "{plan}"')
if args.robot:
    header = header.replace("plan = ", f'robot = "{pathlib.Path(args.robot).resolve().as_posix()}"\nplan = ', 1)
for seed in range(first, last + 1):
    rng = random.Random(seed)

    def draw(lo, hi):
        return round(rng.choice([lo, hi, 0.0, rng.uniform(lo, hi), rng.uniform(lo, hi)]), 3)

    text = header.replace('name = "command-drive-lmpc"', f'name = "random-drive-{seed}"')
    for k in range(30):
        vx, vy, wz = draw(-0.15, 0.3), draw(-args.lateral, args.lateral), draw(-0.3, 0.3)
        text += f"[[command]]\nt = {1.0 + 2 * k}\nvx = {vx}\nvy = {vy}\nwz = {wz}\n\n"
    text += "[[command]]\nt = 61.0\nstop = true\n"
    (out / f"random_drive_{seed}.toml").write_text(text)
    print(out / f"random_drive_{seed}.toml")
