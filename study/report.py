#!/usr/bin/env python3
"""Renders the study's results (study/run.py's results.json) beside the paper's.

    study/report.py out/study/results.json --docs docs/study
    study/report.py --check out/study-quick/results.json --docs out/study-quick/report \
        --tactile target/debug/tactile

Writes DOCS/README.md (Tables I and II with the paper's numbers beside ours,
the run's configuration, seeds, machine and wall time, what agrees and what
does not) and the per-metric figures as SVG. --check verifies a rendered run:
every planned task ran and succeeded, the tables hold the numbers of the
results (recomputed apart from the renderer), each trained model loads
(`tactile policy check`), and a local Ray listened on loopback only.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import math
import re
import subprocess
import sys
from pathlib import Path

ROBOTS = ["lbr_med", "panda", "gantry3d", "duaro1"]
ROBOT_NAMES = {"lbr_med": "LBR Med", "panda": "Panda", "gantry3d": "3D Gantry", "duaro1": "duAro1"}
# The paper's row order (Tables I and II).
VARIANTS = [
    "tac-resnet-e2e", "tac-cnn-e2e", "tac-resnet-pt", "tac-cnn-pt",
    "sf-resnet-e2e", "sf-sfe-e2e", "sf-resnet-pt", "sf-sfe-pt",
    "hhd-resnet-e2e", "hhd-sfe-e2e", "hhd-resnet-pt", "hhd-sfe-pt",
]


def display(v: str) -> str:
    """tac-cnn-pt -> TAC-CNN-PT, resnet -> ResNet as the paper writes it."""
    return "-".join({"resnet": "ResNet"}.get(p, p.upper()) for p in v.split("-"))


# Paper, Table I: Fréchet distance from the straight-line path, mm, mean and
# standard deviation over the 3 goal locations (LBR Med, Panda, 3D Gantry, duAro1).
PAPER_FRECHET_MM = {
    "tac-resnet-e2e": [(989, 334), (190, 66.7), (286, 36.3), (351, 127)],
    "tac-cnn-e2e": [(521, 268), (175, 27.8), (212, 52.3), (209, 76.5)],
    "tac-resnet-pt": [(922, 355), (199, 54.6), (268, 64.9), (435, 153)],
    "tac-cnn-pt": [(813, 197), (166, 81.6), (344, 59.8), (260, 89.5)],
    "sf-resnet-e2e": [(563, 264), (102, 23.5), (273, 67.6), (106, 27.2)],
    "sf-sfe-e2e": [(379, 237), (35.0, 12.3), (99.3, 52.2), (87.5, 49.0)],
    "sf-resnet-pt": [(186, 97.7), (80.5, 75.1), (194, 125), (211, 73.5)],
    "sf-sfe-pt": [(132, 69.9), (103, 57.4), (91.1, 17.5), (116, 17.6)],
    "hhd-resnet-e2e": [(360, 137), (103, 63.7), (257, 63.2), (218, 118)],
    "hhd-sfe-e2e": [(267, 173), (138, 14.5), (133, 36.8), (155, 88.4)],
    "hhd-resnet-pt": [(295, 165), (38.9, 9.26), (247, 81.0), (61.8, 22.7)],
    "hhd-sfe-pt": [(76.8, 10.9), (38.4, 8.93), (177, 106), (74.4, 33.1)],
}
# Paper, Table II: success %, mean over the 3 goals. TAC is left out of the
# paper's table: "TAC ... generated no successes" (§V.D), so 0.
PAPER_SUCCESS = {
    "tac-resnet-e2e": [0, 0, 0, 0],
    "tac-cnn-e2e": [0, 0, 0, 0],
    "tac-resnet-pt": [0, 0, 0, 0],
    "tac-cnn-pt": [0, 0, 0, 0],
    "sf-resnet-e2e": [0.00, 0.00, 0.00, 0.00],
    "sf-sfe-e2e": [33.33, 66.67, 100.00, 0.00],
    "sf-resnet-pt": [33.33, 66.67, 66.67, 0.00],
    "sf-sfe-pt": [66.67, 66.67, 33.33, 0.00],
    "hhd-resnet-e2e": [0.00, 0.00, 33.33, 0.00],
    "hhd-sfe-e2e": [33.33, 100.00, 0.00, 0.00],
    "hhd-resnet-pt": [33.33, 0.00, 100.00, 33.33],
    "hhd-sfe-pt": [66.67, 66.67, 100.00, 33.33],
}
# Paper §V.A-B (the text of its Figs. 4-5): success over all embodiments.
PAPER_FIG_SUCCESS = {"tac-cnn-pt": 0, "sf-sfe-pt": 42, "hhd-sfe-pt": 67,
                     "hhd-sfe-e2e": 42, "hhd-resnet-pt": 33, "hhd-resnet-e2e": 8}

# The six metrics (§IV.B.3); `valid` says on which trials the paper counts
# each: RMSE, path inefficiency and duration on successful trials only.
METRICS = [
    ("success", "Success rate", "%", "all"),
    ("frechet_m", "Fréchet distance", "mm", "all"),
    ("rmse_m", "Projected RMSE", "mm", "success"),
    ("path_inefficiency", "Path inefficiency", "ratio", "success"),
    ("resistive_force_n", "Resistive force", "N", "all"),
    ("duration_s", "Task duration", "s", "success"),
]
SCALE = {"success": 100.0, "frechet_m": 1000.0, "rmse_m": 1000.0}


def mean(xs):
    return sum(xs) / len(xs) if xs else float("nan")


def std(xs):
    """Population standard deviation (the spread of the values themselves)."""
    if not xs:
        return float("nan")
    m = mean(xs)
    return math.sqrt(sum((x - m) ** 2 for x in xs) / len(xs))


def ok_trials(results):
    return [t for t in results["trials"] if t["rc"] == 0 and t["metrics"]]


def value(t, metric):
    m = t["metrics"]
    v = float(m["success"]) if metric == "success" else m[metric]
    return v * SCALE.get(metric, 1.0)


def goal_means(trials, variant, robot, metric):
    """Per goal, the mean over seeds, operators and objects."""
    out = {}
    for t in trials:
        if t["variant"] == variant and t["robot"] == robot:
            out.setdefault(t["goal"], []).append(value(t, metric))
    return {g: mean(v) for g, v in sorted(out.items())}


def table_cell(trials, variant, robot, metric):
    """The paper's cell: mean and std over the goals of the per-goal means."""
    g = list(goal_means(trials, variant, robot, metric).values())
    return (mean(g), std(g)) if g else None


def pooled(trials, variant, metric):
    """Over all embodiments and trials (the figures): mean, 1 sigma, count."""
    vs = [value(t, metric) for t in trials if t["variant"] == variant
          and (dict((m[0], m[3]) for m in METRICS)[metric] == "all" or t["metrics"]["success"])]
    return (mean(vs), std(vs), len(vs))


def fmt(x: float) -> str:
    """Three significant figures, as the paper prints."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if x == 0:
        return "0"
    digits = max(0, 2 - int(math.floor(math.log10(abs(x)))))
    return f"{x:.{digits}f}"


# --- SVG ---------------------------------------------------------------------

PALETTE = {"tac": "#c9792b", "sf": "#4c7fb8", "hhd": "#3a9a5b"}


def esc(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def bar_chart(title, unit, bars, paper=None, width=None, height=260):
    """bars: [(label, mean, sd, n, colour)], paper: {label: value}. One SVG."""
    n = len(bars)
    bw = 34
    gap = 16
    left, right, top, bottom = 56, 56, 30, 92
    width = width or max(260, left + right + n * (bw + gap))
    plot_h = height - top - bottom
    tops = [m + (s if not math.isnan(s) else 0) for _, m, s, c, _ in bars if c and not math.isnan(m)]
    tops += [v for v in (paper or {}).values()]
    ymax = max(tops + [1e-9]) * 1.1
    if unit == "%":
        ymax = 110.0
    y = lambda v: top + plot_h * (1 - v / ymax)  # noqa: E731
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" font-family="DejaVu Sans, sans-serif" font-size="10">',
           f'<rect width="{width}" height="{height}" fill="white"/>',
           f'<text x="{width / 2:.0f}" y="16" text-anchor="middle" font-size="12">{esc(title)} ({esc(unit)})</text>',
           f'<line x1="{left}" y1="{top}" x2="{left}" y2="{top + plot_h}" stroke="#333"/>',
           f'<line x1="{left}" y1="{top + plot_h}" x2="{width - right}" y2="{top + plot_h}" stroke="#333"/>']
    for k in range(5):
        v = ymax / 1.1 * k / 4 if unit != "%" else 25 * k
        out.append(f'<line x1="{left - 3}" y1="{y(v):.1f}" x2="{width - right}" y2="{y(v):.1f}" stroke="#eee"/>')
        out.append(f'<text x="{left - 5}" y="{y(v) + 3:.1f}" text-anchor="end">{fmt(v)}</text>')
    for i, (label, m, s, count, colour) in enumerate(bars):
        x = left + gap / 2 + i * (bw + gap)
        cx = x + bw / 2
        if not count or math.isnan(m):
            out.append(f'<rect x="{x:.1f}" y="{top + plot_h - 14}" width="{bw}" height="14" fill="#bbb"/>')
            out.append(f'<text x="{cx:.1f}" y="{top + plot_h - 18}" text-anchor="middle" font-size="8">no success</text>')
        else:
            out.append(f'<rect x="{x:.1f}" y="{y(m):.1f}" width="{bw}" height="{top + plot_h - y(m):.1f}" '
                       f'fill="{colour}"><title>{esc(label)}: {fmt(m)} ± {fmt(s)} {esc(unit)} (n = {count})</title></rect>')
            if s > 0:
                out.append(f'<line x1="{cx:.1f}" y1="{y(min(m + s, ymax)):.1f}" x2="{cx:.1f}" '
                           f'y2="{y(max(m - s, 0)):.1f}" stroke="#222"/>')
        if paper and label in paper:
            py = y(paper[label])
            out.append(f'<path d="M{cx - 6:.1f},{py:.1f} h12" stroke="#d11" stroke-width="2.5">'
                       f'<title>paper: {fmt(paper[label])} {esc(unit)}</title></path>')
        out.append(f'<text transform="translate({cx + 3:.1f},{top + plot_h + 8}) rotate(45)" '
                   f'font-size="9">{esc(display(label))}</text>')
    if paper:
        out.append(f'<path d="M{width - 118},{top - 6} h12" stroke="#d11" stroke-width="2.5"/>'
                   f'<text x="{width - 102}" y="{top - 2}">paper</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def figures(results, docs: Path) -> list[tuple[str, str]]:
    """The paper's per-metric figures: by representation, by encoder, all."""
    trials = ok_trials(results)
    ran = [v for v in VARIANTS if any(t["variant"] == v for t in trials)]
    made = []

    def bars(variants, metric):
        return [(v, *pooled(trials, v, metric), PALETTE[v.split("-")[0]]) for v in variants]

    groups = [
        ("representation", "by representation, pre-trained small encoders (paper Fig. 4)",
         ["tac-cnn-pt", "sf-sfe-pt", "hhd-sfe-pt"], ["success", "frechet_m", "resistive_force_n"]),
        ("encoder", "HHD by encoder and training strategy (paper Fig. 5)",
         ["hhd-resnet-e2e", "hhd-sfe-e2e", "hhd-resnet-pt", "hhd-sfe-pt"],
         ["success", "frechet_m", "resistive_force_n"]),
        ("all", "all variants, all metrics (paper Fig. 7)", VARIANTS, [m[0] for m in METRICS]),
    ]
    for name, caption, variants, metrics in groups:
        variants = [v for v in variants if v in ran]
        if not variants:
            continue
        for metric in metrics:
            title, unit = next((m[1], m[2]) for m in METRICS if m[0] == metric)
            paper = {v: PAPER_FIG_SUCCESS[v] for v in variants if v in PAPER_FIG_SUCCESS} \
                if metric == "success" and name != "all" else None
            if metric == "frechet_m":
                paper = {v: mean([c[0] for c in PAPER_FRECHET_MM[v]]) for v in variants}
            if metric == "success" and name == "all":
                paper = {v: mean(PAPER_SUCCESS[v]) for v in variants}
            file = f"{name}-{metric.replace('_', '-')}.svg"
            (docs / file).write_text(bar_chart(title, unit, bars(variants, metric), paper))
            made.append((file, caption))
    return made


# --- Markdown -----------------------------------------------------------------

def spearman(a, b):
    """Rank correlation of two equal-length lists (average ranks for ties)."""
    def ranks(xs):
        order = sorted(range(len(xs)), key=lambda i: xs[i])
        r = [0.0] * len(xs)
        i = 0
        while i < len(order):
            j = i
            while j + 1 < len(order) and xs[order[j + 1]] == xs[order[i]]:
                j += 1
            for k in range(i, j + 1):
                r[order[k]] = (i + j) / 2
            i = j + 1
        return r
    ra, rb = ranks(a), ranks(b)
    ma, mb = mean(ra), mean(rb)
    num = sum((x - ma) * (y - mb) for x, y in zip(ra, rb))
    den = math.sqrt(sum((x - ma) ** 2 for x in ra) * sum((y - mb) ** 2 for y in rb))
    return num / den if den else float("nan")


def findings(results) -> list[str]:
    """What agrees with the paper and what does not, each computed."""
    trials = ok_trials(results)
    ran = [v for v in VARIANTS if any(t["variant"] == v for t in trials)]
    robots = [r for r in ROBOTS if any(t["robot"] == r for t in trials)]
    succ = {v: pooled(trials, v, "success")[0] for v in ran}
    fre = {v: pooled(trials, v, "frechet_m")[0] for v in ran}
    out = []

    def verdict(ok):
        return "**agrees**" if ok else "**does not agree**"

    if "hhd-sfe-pt" in ran and len(ran) > 1:
        best = max(succ.values())
        rank = 1 + sum(1 for v in ran if succ[v] > succ["hhd-sfe-pt"])
        out.append(f"HHD-SFE-PT is among the most successful (paper: on every robot): ours {fmt(succ['hhd-sfe-pt'])} % "
                   f"success, rank {rank} of {len(ran)} (best {fmt(best)} %): "
                   f"{verdict(succ['hhd-sfe-pt'] >= best - 1e-9)}.")
        frank = 1 + sum(1 for v in ran if fre[v] < fre["hhd-sfe-pt"])
        out.append(f"Fréchet distance of HHD-SFE-PT: ours {fmt(fre['hhd-sfe-pt'])} mm, rank {frank} of {len(ran)} "
                   f"(paper: {fmt(mean([c[0] for c in PAPER_FRECHET_MM['hhd-sfe-pt']]))} mm, rank 1 of 12 on the "
                   f"robots' mean): {verdict(frank == 1)}.")
    rep = [v for v in ("hhd-sfe-pt", "sf-sfe-pt", "tac-cnn-pt") if v in ran]
    if len(rep) >= 2:
        order = sorted(rep, key=lambda v: -succ[v])
        paper_order = [v for v in ("hhd-sfe-pt", "sf-sfe-pt", "tac-cnn-pt") if v in rep]
        out.append("Representation (pre-trained small encoders), success: ours "
                   + ", ".join(f"{display(v)} {fmt(succ[v])} %" for v in order)
                   + "; paper HHD 67 % > SF 42 % > TAC 0 %: "
                   + verdict(all(succ[a] > succ[b] for a, b in zip(paper_order, paper_order[1:]))) + ".")
    enc = [v for v in ("hhd-sfe-pt", "hhd-sfe-e2e", "hhd-resnet-pt", "hhd-resnet-e2e") if v in ran]
    if len(enc) >= 2:
        out.append("HHD by encoder, success: ours " + ", ".join(f"{display(v)} {fmt(succ[v])} %" for v in enc)
                   + "; paper SFE-PT 67 % > SFE-E2E 42 % > ResNet-PT 33 % > ResNet-E2E 8 %: "
                   + verdict(all(succ[a] > succ[b] for a, b in zip(enc, enc[1:]))) + ".")
    if len(ran) >= 3:
        ours = [fre[v] for v in ran]
        paper = [mean([PAPER_FRECHET_MM[v][ROBOTS.index(r)][0] for r in robots]) for v in ran]
        rho = spearman(ours, paper)
        out.append(f"Ordering of the variants by Fréchet distance (mean over the robots that ran), Spearman's "
                   f"ρ against the paper's = {fmt(rho)} over {len(ran)} variants: "
                   f"{verdict(rho > 0.5)} (ρ > 0.5 taken as agreement).")
        ours_s = [succ[v] for v in ran]
        paper_s = [mean([PAPER_SUCCESS[v][ROBOTS.index(r)] for r in robots]) for v in ran]
        rho_s = spearman(ours_s, paper_s)
        out.append(f"Ordering by success, Spearman's ρ = {fmt(rho_s)}: {verdict(rho_s > 0.5)}.")
    overall = mean([value(t, "frechet_m") for t in trials])
    paper_all = mean([c[0] for v in ran for c in PAPER_FRECHET_MM[v]])
    out.append(f"Scale: our Fréchet distances average {fmt(overall)} mm against the paper's {fmt(paper_all)} mm for "
               f"the same variants; our success averages {fmt(mean([value(t, 'success') for t in trials]))} % "
               f"against {fmt(mean([s for v in ran for s in PAPER_SUCCESS[v]]))} %.")
    return out


def render(results, docs: Path) -> str:
    docs.mkdir(parents=True, exist_ok=True)
    cfg = results["config"]
    trials = ok_trials(results)
    ran = [v for v in VARIANTS if any(t["variant"] == v for t in trials)]
    robots = [r for r in ROBOTS if r in cfg["robots"]]
    m = results["machine"]
    lines = [
        f"# The paper's 12-variant study: run `{results['label']}`",
        "",
        "Generated by `study/report.py` from `results.json` (written by `study/run.py`, each training and each "
        "trial one Ray task). `make study` runs the full form and writes this page again.",
        "",
    ]
    if results.get("note"):
        lines += [f"> {results['note']}", ""]
    planned = results["planned"]
    full = (len(cfg["variants"]) == 12 and len(cfg["seeds"]) == 3 and len(robots) == 4
            and len(cfg["goals"]) == 3 and len(cfg["operators"]) == 3)
    if not full:
        lines += [
            "> **This is not the full study.** It ran " + f"{len(cfg['variants'])} variant(s) x {len(cfg['seeds'])} "
            f"seed(s) on {len(robots)} robot(s) x {len(cfg['goals'])} goal(s) x {len(cfg['operators'])} operator(s)"
            + (f", with a reduced training budget (at most {cfg['epochs']} epochs of behaviour cloning, "
               f"{cfg['pretrain_epochs']} of pre-training, patience {cfg['patience']}, {cfg['episodes']} demonstration "
               f"episodes, {cfg['contacts']} pre-training contacts)" if cfg["epochs"] is not None else "")
            + ". What did not run: " + not_run(cfg) + ". `make study` (the full form: 12 variants x 3 seeds, 4 "
            "students x 3 goals x 3 operators, the budget of `make train`) runs the rest. Its numbers say the "
            "pipeline works end to end; they are not the study's result.",
            "",
        ]
    lines += ["## Table I: Fréchet distance from the straight-line path (mm, ↓)", "",
              "Mean ± standard deviation over the goals of each goal's mean (over seeds, operators and objects); "
              "the paper's figure after the slash.", ""]
    lines.append("| Method | " + " | ".join(ROBOT_NAMES[r] + " (ours / paper)" for r in robots) + " |")
    lines.append("|---" * (len(robots) + 1) + "|")
    for v in ran:
        cells = []
        for r in robots:
            c = table_cell(trials, v, r, "frechet_m")
            p = PAPER_FRECHET_MM[v][ROBOTS.index(r)]
            ours = f"{fmt(c[0])} ± {fmt(c[1])}" if c else "–"
            cells.append(f"{ours} / {fmt(p[0])} ± {fmt(p[1])}")
        lines.append(f"| {display(v)} | " + " | ".join(cells) + " |")
    lines += ["", "## Table II: task success rate (%, ↑)", "",
              "Mean over the goals; the paper's after the slash (the paper leaves TAC out of its table: it had no "
              "successes).", ""]
    lines.append("| Method | " + " | ".join(ROBOT_NAMES[r] + " (ours / paper)" for r in robots) + " |")
    lines.append("|---" * (len(robots) + 1) + "|")
    for v in ran:
        cells = []
        for r in robots:
            c = table_cell(trials, v, r, "success")
            p = PAPER_SUCCESS[v][ROBOTS.index(r)]
            cells.append(f"{fmt(c[0]) if c else '–'} / {p:.2f}")
        lines.append(f"| {display(v)} | " + " | ".join(cells) + " |")
    lines += ["", "## Figures", "",
              "Bars: our mean over all trials on all robots that ran, error bars 1σ (RMSE, path inefficiency and "
              "duration over successful trials only, as the paper counts them; grey: no success). Red ticks: the "
              "paper's figure where its text or tables give one (success from §V.A-B and Table II, Fréchet as the "
              "mean of Table I over the robots).", ""]
    last = None
    for file, caption in figures(results, docs):
        if caption != last:
            lines += ["", f"**{caption}**", ""]
            last = caption
        lines.append(f"![{file}]({file})")
    lines += ["", "## What agrees and what does not", ""]
    lines += [f"- {f}" for f in findings(results)]
    lines += ["", "Why we think so: see *Reading the comparison* below.", ""]
    lines += ["## The run", "",
              f"- Label: `{results['label']}` (form: {results['form']}), commit `{results['commit']}`, "
              f"started {results['started_utc']}, wall time {results['wall_s']:.0f} s "
              f"({results['wall_s'] / 60:.1f} min).",
              f"- Machine: {m['cores']} cores, {m['cpu']}, {m['os']}, Python {m['python']}.",
              f"- Ray {results['ray']['version']} ({results['ray']['kind']}"
              + (", bound to loopback, no dashboard" if results["ray"]["kind"] == "local" else
                 f", {results['ray']['address']}") + f"), {results['ray']['num_cpus_per_task']} CPU per task.",
              f"- Binaries: `{results['bin_dir']}`.",
              f"- Variants: {', '.join(display(v) for v in cfg['variants'])}.",
              f"- Model seeds: {cfg['seeds']}; students: {', '.join(ROBOT_NAMES[r] for r in robots)}; goals: "
              f"{cfg['goals']}; operators (seeds of the population's draw): {cfg['operators']}; evaluation "
              f"objects: {cfg['objects'] if cfg['objects'] is not None else 'in turn, trial_grid order'}; "
              f"{cfg['trial_seconds']} simulated s per trial.",
              f"- `tactile eval` took --operator: {results['eval_flags']['operator']}, --object: "
              f"{results['eval_flags']['object']}; a trial's --seed: "
              f"{results.get('trial_seed', '1000 x model seed + 10 x operator + goal')}.",
              f"- Data (one task each, shared by every training): {cfg['episodes']} demonstration episodes of "
              f"{cfg['seconds']} s, {cfg['contacts']} pre-training contacts, TAC images "
              f"{cfg['tac'] or 'not built'}.",
              "- Training budget, the same for every variant: "
              + (f"at most {cfg['epochs']} epochs of behaviour cloning and {cfg['pretrain_epochs']} of pre-training, "
                 f"patience {cfg['patience']}" if cfg["epochs"] is not None else
                 "tactile-train's default, at most 60 epochs of behaviour cloning and 60 of pre-training, each "
                 "stopped after 10 epochs without a better validation loss")
              + " (the best epoch's weights kept).",
              f"- Tasks: {len(results['data'])}/{planned['data']} data, {len(results['trainings'])}/"
              f"{planned['trainings']} trainings, {len(results['trials'])}/{planned['trials']} trials; "
              f"failed: {sum(1 for r in results['data'] + results['trainings'] + results['trials'] if r['rc'])}.",
              "", "### Trainings", "",
              "| Variant | Seed | Epochs run (pre-training) | Best epoch | Val. loss | Val. cosine | "
              "s per epoch (pre-training) | Task s |",
              "|---|---|---|---|---|---|---|---|"]
    for t in sorted(results["trainings"], key=lambda t: (VARIANTS.index(t["variant"]), t["seed"])):
        if not t["card"]:
            lines.append(f"| {display(t['variant'])} | {t['seed']} | failed | | | | | {t['wall_s']:.0f} |")
            continue
        tr = t["card"]["training"]
        pe = f" ({tr['pretrain_epochs_run']})" if tr.get("pretrain_epochs_run") is not None else ""
        ps = f" ({tr['pretrain_epoch_seconds']:.1f})" if tr.get("pretrain_epoch_seconds") is not None else ""
        lines.append(f"| {display(t['variant'])} | {t['seed']} | {tr['epochs_run']}{pe} | {tr['best_epoch']} | "
                     f"{tr['val']['loss']:.4f} | {tr['val']['cosine']:.3f} | {tr['epoch_seconds']:.2f}{ps} | "
                     f"{t['wall_s']:.0f} |")
    lines += [""] + (estimate(results) or [])
    lines += [RUNNING, READING, ""]
    return "\n".join(lines) + "\n"


# The full form's training set, from the shipped model's card (62 episodes,
# `make train`): training samples after the filter and the 3 noisy copies,
# and the pre-training contacts less their held-out tenth.
FULL_TRAIN_SAMPLES = 8100
FULL_PRETRAIN_SAMPLES = 1800
FULL_DEMO_SECONDS = 62 * 14.5
FULL_TRIALS_PER_MODEL = 4 * 3 * 3
FULL_SEEDS = 3


def estimate(results) -> list[str] | None:
    """The full form's wall time on this run's machine, scaled from what
    this run measured: each variant's seconds per sample-epoch (both
    phases), each trial's wall time, the demonstrations' seconds per
    simulated second. Trainings and trials share the cores; the longest
    single training bounds the wall time from below."""
    cores = results["machine"]["cores"] or 1
    cards = {}
    for t in results["trainings"]:
        if t["card"]:
            cards.setdefault(t["variant"], []).append(t["card"]["training"])
    if not cards:
        return None
    trial_s = {}
    for t in results["trials"]:
        if t["rc"] == 0:
            trial_s.setdefault(t["variant"], []).append(t["wall_s"])
    demos = next((d for d in results["data"] if d["kind"] == "demos"), None)
    cfg = results["config"]
    data_s = demos["wall_s"] / (cfg["episodes"] * cfg["seconds"]) * FULL_DEMO_SECONDS if demos else 0.0
    rows, totals = [], {}
    for epochs in (25, 60):
        cpu = 0.0
        longest = 0.0
        for v in VARIANTS:
            if v not in cards:
                continue
            cs = cards[v]
            bc = mean([c["epoch_seconds"] / max(c["split_sizes"][0], 1) for c in cs])
            pre = mean([c["pretrain_epoch_seconds"] / max(cfg["contacts"] * 0.9, 1) for c in cs
                        if c.get("pretrain_epoch_seconds")]) if v.endswith("-pt") else 0.0
            pre = 0.0 if math.isnan(pre) else pre
            one = epochs * (bc * FULL_TRAIN_SAMPLES + pre * FULL_PRETRAIN_SAMPLES)
            longest = max(longest, one)
            cpu += FULL_SEEDS * one + FULL_SEEDS * FULL_TRIALS_PER_MODEL * mean(trial_s.get(v, [0.0]))
            if epochs == 25:
                rows.append(f"| {display(v)} | {bc * FULL_TRAIN_SAMPLES:.1f} | "
                            f"{pre * FULL_PRETRAIN_SAMPLES:.1f} | {one / 3600:.2f} | "
                            f"{mean(trial_s.get(v, [float('nan')])):.1f} |")
        wall = max(cpu / cores, longest) + data_s
        totals[epochs] = (cpu, longest, wall)
    missing = [display(v) for v in VARIANTS if v not in cards]
    out = ["## What the full form costs", "",
           f"Scaled from this run's measurements on its machine ({cores} cores): each variant's seconds per "
           f"training sample and epoch times the full training set ({FULL_TRAIN_SAMPLES} samples, "
           f"{FULL_PRETRAIN_SAMPLES} pre-training contacts), each trial's wall time, and the demonstrations' "
           f"seconds per simulated second ({data_s / 60:.0f} min for 62 episodes in one task).", "",
           "| Variant | s per epoch, behaviour cloning | s per epoch, pre-training | h per training at 25 + 25 "
           "epochs | s per trial |", "|---|---|---|---|---|", *rows, ""]
    for epochs, (cpu, longest, wall) in totals.items():
        out.append(f"- {epochs} epochs per phase"
                   + (" (the stopping rule's likely stop: the shipped HHD-SFE-PT's best epoch was 12, plus "
                      "patience 10)" if epochs == 25 else " (the budget's ceiling: no early stop)")
                   + f": {cpu / 3600:.1f} CPU-hours, the longest training {longest / 3600:.1f} h, "
                   f"so about **{wall / 3600:.1f} h** of wall time on {cores} cores.")
    if missing:
        out.append(f"- Not measured in this run (left out of the sums): {', '.join(missing)}.")
    out.append("- The run's binaries were the debug build (dependencies, candle's kernels among them, at "
               "opt-level 2, and so are the SDK, the simulator and the training crate; the CLI at 1) where bin_dir says target/debug or a copy of it; `make study` "
               "uses the release build, somewhat faster.")
    return out + [""]


def not_run(cfg) -> str:
    missing = []
    nv = [v for v in VARIANTS if v not in cfg["variants"]]
    if nv:
        missing.append(f"{len(nv)} variant(s) ({', '.join(display(v) for v in nv)})")
    if len(cfg["seeds"]) < 3:
        missing.append(f"seeds beyond {cfg['seeds']}")
    nr = [ROBOT_NAMES[r] for r in ROBOTS if r not in cfg["robots"]]
    if nr:
        missing.append("the students " + ", ".join(nr))
    if len(cfg["operators"]) < 3:
        missing.append(f"operators beyond {cfg['operators']}")
    if cfg["epochs"] is not None:
        missing.append("the full training budget")
    return "; ".join(missing) or "nothing"


RUNNING = """## Running it

- `make study`: the full form (12 variants x 3 seeds; 4 students x 3 goals x 3 operators; 62 demonstration
  episodes and 2,000 pre-training contacts as `make train`; the release binaries). It writes
  `out/study/results.json` and the models in `out/study/models/`, renders this page and its figures into
  `docs/study/`, copies the results beside them, and checks them (`study/report.py --check`: every planned
  task ran and succeeded, the tables hold the numbers of the results, each model passes
  `tactile policy check`, a local Ray listened on loopback only).
- `make study QUICK=1` (run by `make test`): 2 variants (HHD-SFE-PT, SF-SFE-E2E) x 1 seed on the Panda,
  3 goals x 1 operator, 4 demonstration episodes of 8 s, 60 contacts, at most 2 + 2 epochs, the debug
  binaries; rendered into `out/study-quick/report/` and checked the same way.
- Other forms: `study/run.py --help` (variants, seeds, robots, goals, operators, objects, data and budget),
  then `study/report.py OUT/results.json --docs DIR`.
- Ray: each data set, training and trial is one task asking for 1 CPU, and each tool runs with one worker
  thread (RAYON_NUM_THREADS=1), so a 2-core machine runs two at a time. Ray starts its workers at nice 15
  (`RAY_worker_niceness`), so on a shared machine the study yields to other work. Without `RAY_ADDRESS`, `run.py`
  starts a local Ray with no dashboard, bound to loopback: Ray 2.60 replaces `_node_ip_address="127.0.0.1"`
  by the machine's address, so `run.py` sets Ray's single-machine mode
  (`RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`), with which the node's address is 127.0.0.1 and the GCS, raylet,
  object manager and workers listen on 127.0.0.1 only (recorded in `results.json` under
  `ray.listening` and checked).
- `RAY_ADDRESS=HOST:6379 make study` (or `ray://HOST:10001`) sends the same job to a running cluster
  (`ray.init(address=os.environ["RAY_ADDRESS"])`). The data sets and the models travel as Ray objects (the
  bytes in the task's arguments and results), so the nodes need no shared folder for them; what they do
  need is the two binaries (`--bin-dir`, default `target/release` of the checkout) and ONNX Runtime
  (`ORT_DYLIB_PATH`) at the same paths as on the driver, i.e. the same image or a shared filesystem
  mounted at the same place. Results come back to the driver, which writes them.

"""

READING = """## Reading the comparison

- The world is simulated: the demonstrations and the students are libtactile's simulated GelSlim and
  robots (tactile-sim), with the nuisances of issue 17 (sensor artifacts, grasp nuisances, operators drawn
  from a population) as far as they had landed at the run's commit. The paper's robots, gels, objects and
  operator are real. Absolute figures (mm, %) are therefore not expected to match; the comparison is of
  orderings: which representation, encoder and strategy transfer better.
- The paper trained each variant once per goal (3 seeds for 3 goals, 12 evaluations per variant); we train
  every seed and evaluate it on every goal and operator, so our spread mixes seeds, goals and operators.
- Our budget is the same for every variant (at most 60 + 60 epochs with patience 10 on the validation loss);
  the paper does not state its budget. A ResNet-18 epoch costs about 125 times an SFE epoch here
  (measured: 19 s against 0.15 s on 707 samples of HHD, debug build, one core; a TAC ResNet epoch 151 s),
  which is why the full form needs a cluster or hours.
- Where a row disagrees with the paper, the likeliest reasons are the simulated world's remaining
  simplicity (one demonstration robot, synthetic textures), the operators' model, and for reduced runs the
  budget and the small training set."""


# --- the check -------------------------------------------------------------------

def check(results_path: Path, docs: Path, tactile: str | None) -> list[str]:
    """Every planned task ran, the tables hold the results' numbers, the
    models load, a local Ray listened on loopback only. Returns problems."""
    results = json.loads(results_path.read_text())
    cfg = results["config"]
    problems = []
    # 1. Every task ran, each once, and succeeded.
    grid = [(g, o) for g in cfg["goals"] for o in cfg["operators"]]
    if cfg["objects"] is None:
        # trial_grid's: trial n (goal slowest, then operator) holds object n mod 5.
        per_model = [(g, o, n % 5) for n, (g, o) in enumerate(grid)]
    else:
        per_model = [(g, o, k) for g, o in grid for k in cfg["objects"]]
    want = {(v, s, r, g, o, k) for v in cfg["variants"] for s in cfg["seeds"] for r in cfg["robots"]
            for g, o, k in per_model}
    got = [(t["variant"], t["model_seed"], t["robot"], t["goal"], t["operator"], t["object"])
           for t in results["trials"]]
    if len(results["data"]) != 2:
        problems.append(f"{len(results['data'])} data tasks, want 2")
    if sorted((t["variant"], t["seed"]) for t in results["trainings"]) != sorted(
            (v, s) for v in cfg["variants"] for s in cfg["seeds"]):
        problems.append("the trainings are not the variants x seeds planned")
    if set(got) != want or len(got) != len(want):
        problems.append(f"{len(got)} trials ({len(set(got))} distinct) against {len(want)} planned")
    for r in results["data"] + results["trainings"] + results["trials"]:
        if r["rc"] != 0:
            problems.append(f"a task failed (rc {r['rc']}): {' '.join(map(str, r['argv'][:6]))}...")
    # 2. The tables hold the numbers: recomputed here with plain loops,
    # not with the renderer's functions, and read back from the Markdown.
    md = (docs / "README.md").read_text()
    sections = {"I": md.split("## Table I")[1].split("## Table II")[0],
                "II": md.split("## Table II")[1].split("## Figures")[0]}
    for table, metric, scale in (("I", "frechet_m", 1000.0), ("II", "success", 100.0)):
        rows = {}
        for line in sections[table].splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) == len(cfg["robots"]) + 1 and re.match(r"^(TAC|SF|HHD)-", cells[0]):
                rows[cells[0].lower()] = cells[1:]
        robots = [r for r in ROBOTS if r in cfg["robots"]]
        for v in cfg["variants"]:
            row = rows.get(v)
            if row is None:
                problems.append(f"Table {table} has no row {v}")
                continue
            for r, cell in zip(robots, row):
                per_goal = []
                for g in cfg["goals"]:
                    xs = [(float(t["metrics"]["success"]) if metric == "success" else t["metrics"][metric]) * scale
                          for t in results["trials"] if t["variant"] == v and t["robot"] == r and t["goal"] == g
                          and t["metrics"]]
                    if xs:
                        per_goal.append(sum(xs) / len(xs))
                ours = cell.split("/")[0].strip()
                shown = float(ours.split("±")[0])
                expect = sum(per_goal) / len(per_goal)
                if abs(shown - expect) > max(0.006 * abs(expect), 0.006):
                    problems.append(f"Table {table} {v} {r}: shows {ours}, the results give {expect:.4g}")
                if table == "I":
                    sd = float(ours.split("±")[1])
                    esd = math.sqrt(sum((x - expect) ** 2 for x in per_goal) / len(per_goal))
                    if abs(sd - esd) > max(0.006 * esd, 0.006):
                        problems.append(f"Table I {v} {r}: std {sd}, the results give {esd:.4g}")
    for f in re.findall(r"!\[[^]]*\]\(([^)]+\.svg)\)", md):
        if not (docs / f).is_file():
            problems.append(f"figure {f} is missing")
    # 3. Each trained model loads.
    if tactile:
        for t in results["trainings"]:
            if not t.get("model"):
                continue
            path = results_path.parent / t["model"]
            p = subprocess.run([tactile, "policy", "check", str(path)], capture_output=True, text=True)
            if p.returncode != 0:
                problems.append(f"tactile policy check {path}: {p.stderr.strip()[-300:]}")
            else:
                try:
                    json.loads(p.stdout)
                except json.JSONDecodeError:
                    problems.append(f"tactile policy check {path} printed no JSON")
    # 4. A local Ray on loopback only.
    if results["ray"]["kind"] == "local":
        listening = results["ray"].get("listening", [])
        if not listening:
            problems.append("no listening sockets recorded for the local Ray")
        for s in listening:
            a = ipaddress.ip_address(s["address"])
            if not (getattr(a, "ipv4_mapped", None) or a).is_loopback:
                problems.append(f"the local Ray listened outside loopback: {s}")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", type=Path)
    ap.add_argument("--docs", type=Path, required=True, help="where README.md and the figures go")
    ap.add_argument("--check", action="store_true", help="check a rendered run instead of rendering")
    ap.add_argument("--tactile", help="the `tactile` binary for --check's policy check")
    args = ap.parse_args()
    if args.check:
        problems = check(args.results, args.docs, args.tactile)
        for p in problems:
            print(f"study check: {p}", file=sys.stderr)
        results = json.loads(args.results.read_text())
        if not problems:
            print(f"study check: {len(results['trainings'])} trainings and {len(results['trials'])} trials ran, "
                  f"the tables hold their numbers, the models load"
                  + (", Ray listened on loopback only" if results["ray"]["kind"] == "local" else ""))
        return 1 if problems else 0
    results = json.loads(args.results.read_text())
    md = render(results, args.docs)
    (args.docs / "README.md").write_text(md)
    print(f"study report: {args.docs / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
