#!/usr/bin/env python3
"""Markdown tables from bench/results/*.json (what BENCHMARK.md shows).
Usage: python bench/report.py [bench/results] > tables.md"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def fmt(v, nd=3):
    return f"{v:.{nd}g}" if isinstance(v, float) else str(v)


def frontend(rows):
    out = [
        "| bench | input | engine | points/s (median) | packets/s | x numpy's speed | "
        "x libpcap-only time |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['bench']} | {r.get('sensor', r.get('input', 'simulated 16 x 1800'))} | "
            f"{r['engine']} | {fmt(r.get('points_per_s_median', ''))} | "
            f"{fmt(r.get('packets_per_s_median', ''))} | {fmt(r.get('ratio_vs_numpy', ''))} | "
            f"{fmt(r.get('ratio_vs_floor', ''))} |"
        )
    return "\n".join(out)


def icp_iterations(rows, iterations=(1, 2, 5, 10, 20)):
    """The paper's Table II: build once + i queries over the same bases (1 thread)."""
    return [
        {
            "workload": r["workload"],
            "engine": r["engine"],
            "iterations": i,
            "total_ms": r["build_ms"] + i * r["query_ms"],
        }
        for r in rows
        if r["threads"] == 1
        for i in iterations
    ]


def nn(rows):
    out = []
    measured = [r for r in rows if "iterations" in r]  # bench_nn.icp_measured
    rows = [r for r in rows if "iterations" not in r]
    for w in dict.fromkeys(r["workload"] for r in rows):
        sub = [r for r in rows if r["workload"] == w]
        r0 = sub[0]
        out.append(
            f"\n**{w}**: {r0['queries']} queries ({r0['frame_points']}-cell frame), "
            f"{r0['bases']} bases, {r0['base_points']} base points\n"
        )
        out.append(
            "| engine | threads | build ms | query ms (min) | total ms | mismatches | "
            "computations mean / p99 / max |"
        )
        out.append("|---|---|---|---|---|---|---|")
        for r in sub:
            comp = (
                f"{r['computations_mean']:.0f} / {r['computations_p99']:.0f} / "
                f"{r['computations_max']}"
                if "computations_mean" in r
                else ""
            )
            out.append(
                f"| {r['engine']} | {r['threads']} | {r['build_ms']:.2f} | "
                f"{r['query_ms']:.2f} ({r['query_ms_min']:.2f}) | {r['total_ms']:.2f} | "
                f"{r['mismatches']} | {comp} |"
            )
    icp = icp_iterations(rows)
    peak = rows[0]["machine"].get("brute_peak_pairs_per_s")
    brute = [r for r in rows if r["engine"] == "lidarnn brute" and r["threads"] == 1]
    if peak and brute:
        pps = [r["queries"] * r["base_points"] / (r["query_ms"] * 1e-3) for r in brute]
        out.append(
            f"\nBrute force, 1 thread: {min(pps):.3g} to {max(pps):.3g} pairs/s; its "
            f"inner loop in L1 (the ceiling): {peak:.3g} pairs/s."
        )
    its = sorted({x["iterations"] for x in icp})
    out.append("\nICP iterations over the same bases, 1 thread: build once + i queries (ms)\n")
    out.append("| workload | engine | " + " | ".join(str(i) for i in its) + " |")
    out.append("|---|---|" + "---|" * len(its))
    for wk, e in dict.fromkeys((x["workload"], x["engine"]) for x in icp):
        vals = {
            x["iterations"]: x["total_ms"] for x in icp if x["workload"] == wk and x["engine"] == e
        }
        out.append(f"| {wk} | {e} | " + " | ".join(f"{vals[i]:.1f}" for i in its) + " |")
    if measured:
        out.append(
            "\nICP iterations, measured (the query frame's error halves each iteration; "
            "1 m cut-off; 1 thread): build once + one query per iteration (ms)\n"
        )
        out.append(
            "| workload | engine | iterations | build | query per iteration | total | "
            "mismatches | x faster than lidarnn kdtree |"
        )
        out.append("|---|---|---|---|---|---|---|---|")
        for r in measured:
            kd = next(
                (
                    x["total_ms"]
                    for x in measured
                    if x["workload"] == r["workload"] and x["engine"] == "lidarnn kdtree"
                ),
                None,
            )
            ratio = f"{kd / r['total_ms']:.2f}" if kd else ""
            out.append(
                f"| {r['workload']} | {r['engine']} | {r['iterations']} | "
                f"{r['build_ms']:.2f} | {r['query_ms']:.2f} | {r['total_ms']:.2f} | "
                f"{r['mismatches']} | {ratio} |"
            )
    return "\n".join(out)


def sequences(doc):
    """bench/sequences.py: odometry on point-cloud sequences, KISS-ICP in the same run."""
    m = doc["machine"]
    out = [
        f"`{doc['command']}` at commit {m.get('commit')}, {m['cores']} cores of an "
        f'"{m["cpu"]}"; drive {doc["drive"]}.',
        "",
        "| workload | peer | threads | frames/s | x KISS-ICP (same threads) | APE rmse (cm) | "
        "RPE rmse (cm / frame) | RPE rmse (deg / frame) | flagged | read + organize (ms, "
        "median) | matching (ms, median) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        st = r.get("stages_ms_median", {})
        decode = st.get("decode")
        match = st["total"] - decode if decode is not None else None
        out.append(
            f"| {r['workload']} | {r['peer']} | {r['threads']} | {r['fps']:.1f} | "
            f"{fmt(r.get('fps_ratio_vs_kiss_icp_same_threads', ''))} | "
            f"{r['ape_m'] * 100:.2f} | {r['rpe_m'] * 100:.2f} | {r['rpe_deg']:.3f} | "
            f"{r.get('flagged', '')} | {fmt(decode) if decode is not None else ''} | "
            f"{fmt(match) if match is not None else ''} |"
        )
    g = doc.get("garage_pcd", {})
    if "frames" in g:
        out += [
            "",
            f"Real garage HDL-32 PCD folder (static, {g['frames']} frames): "
            f"{g['flagged']} flagged, the sensor within {g['max_offset_m'] * 100:.1f} cm of "
            f"where it started, {g['fps']:.0f} frames/s.",
        ]
    return "\n".join(out)


def main():
    d = Path(sys.argv[1] if len(sys.argv) > 1 else "bench/results")
    if (d / "frontend.json").exists():
        print(frontend(json.loads((d / "frontend.json").read_text())))
    if (d / "nn.json").exists():
        print(nn(json.loads((d / "nn.json").read_text())))
    if (d / "sequences.json").exists():
        print(sequences(json.loads((d / "sequences.json").read_text())))


if __name__ == "__main__":
    main()
