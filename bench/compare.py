#!/usr/bin/env python3
"""Rust pipeline vs the Python pipeline, side by side in one run.

Alternates `tactile bench --json --pairs DIR` and `python_pipeline.py --json`
on the same image pairs for several rounds, so both see the same machine
noise, and reports the median tick of each, their ratio, and the stages.
The Rust tick includes both modes' numbers; the Python tick is the
reference pipeline (cv2 Farneback with its default threading, numpy block
mean and natural HHD).
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent


def run_json(cmd):
    out = subprocess.run(cmd, check=False, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"compare: {' '.join(map(str, cmd))} failed:\n{out.stderr}")
    return json.loads(out.stdout)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tactile", default=str(HERE.parent / "target" / "release" / "tactile"))
    parser.add_argument("--pairs", type=pathlib.Path,
                        default=HERE.parent / "tests" / "fixtures" / "reference" / "pipeline")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--ticks", type=int, default=60)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    rust, python = [], []
    for _ in range(args.rounds):
        rust.append(run_json([args.tactile, "bench", "--json", "--pairs", str(args.pairs),
                              "--ticks", str(args.ticks)]))
        python.append(run_json([sys.executable, str(HERE / "python_pipeline.py"), "--json",
                                "--reference", str(args.pairs), "--ticks", str(args.ticks)]))

    def med(rows, *path):
        vals = []
        for r in rows:
            for key in path:
                r = r[key]
            vals.append(r)
        return statistics.median(vals)

    report = {
        "rounds": args.rounds,
        "ticks_per_round": args.ticks,
        "python_tick_p50_us": med(python, "tick", "p50_us"),
        "python_tick_p99_us": med(python, "tick", "p99_us"),
        "python_flow_p50_us": med(python, "flow", "p50_us"),
        "python_hhd_p50_us": med(python, "hhd", "p50_us"),
        "compat_tick_p50_us": med(rust, "tick_compat", "p50_us"),
        "compat_tick_p99_us": med(rust, "tick_compat", "p99_us"),
        "fast_tick_p50_us": med(rust, "tick_fast", "p50_us"),
        "fast_tick_p99_us": med(rust, "tick_fast", "p99_us"),
        "compat_flow_p50_us": med(rust, "stages", "compat", "flow", "p50_us"),
        "compat_hhd_p50_us": med(rust, "stages", "compat", "hhd", "p50_us"),
        "opencv": python[0]["opencv"],
        "python_cv2_threads": python[0]["threads"],
    }
    report["speedup_compat"] = report["python_tick_p50_us"] / report["compat_tick_p50_us"]
    report["speedup_fast"] = report["python_tick_p50_us"] / report["fast_tick_p50_us"]
    if args.json:
        print(json.dumps(report))
        return
    ms = lambda us: f"{us / 1e3:8.3f} ms"
    print(f"{args.rounds} interleaved rounds of {args.ticks} ticks, images from {args.pairs}")
    print(f"python (cv2 {report['opencv']}, {report['python_cv2_threads']} threads) "
          f"tick p50 {ms(report['python_tick_p50_us'])}  p99 {ms(report['python_tick_p99_us'])}")
    print(f"rust compat tick p50 {ms(report['compat_tick_p50_us'])}  p99 {ms(report['compat_tick_p99_us'])}"
          f"  -> {report['speedup_compat']:.2f}x faster")
    print(f"rust fast   tick p50 {ms(report['fast_tick_p50_us'])}  p99 {ms(report['fast_tick_p99_us'])}"
          f"  -> {report['speedup_fast']:.2f}x faster")
    print(f"flow per sensor: python {ms(report['python_flow_p50_us'])}, rust compat {ms(report['compat_flow_p50_us'])}")
    print(f"hhd per sensor:  python {report['python_hhd_p50_us']:.1f} us, rust {report['compat_hhd_p50_us']:.1f} us")


if __name__ == "__main__":
    main()
