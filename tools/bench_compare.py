"""``make bench``: the benchmarks against a committed baseline (issue 21 item 5).

Runs each benchmark of :data:`BENCHES` ``--runs`` times (default 3) through
``neucomp bench ... --json``, takes the median of each figure over the runs,
and compares it with ``benchmarks/baseline.json``.  A figure counts as slower
(or faster) only past a noise-aware threshold: the larger of 10 % and three
times the runs' own spread (median absolute deviation over the median), so a
busy machine does not cry wolf.  It never fails CI (exit 0 whatever it finds;
2 only for bad usage); ``--update`` writes the medians as the new baseline.

The figures compared are wall-clock milliseconds (smaller is better) named in
:data:`BENCHES`; each run's 1-minute load average is printed beside them,
since these machines differ and other work on the cores inflates everything,
and so is the machine speed probe of the benchmarks that take one
(:mod:`benchmarks.machine_speed`: this VM's speed moves by up to 2x within the
hour at the same load).  The probe is context, not a correction: a frame
mixes kinds of work that the machine's slow stretches slow down unequally.

Run: ``make bench`` or ``.venv/bin/python tools/bench_compare.py [--runs 3] [--update]``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = ROOT / "benchmarks" / "baseline.json"
#: name -> (neucomp bench arguments, figures to compare: dotted keys into its JSON)
BENCHES = {
    "pipeline_720p": (["pipeline"], ["per_frame_ms", "render_ms", "nets_ms", "blend_ms"]),
    "pipeline_1080p": (["pipeline", "--size", "1920x1080"], ["per_frame_ms", "render_ms", "nets_ms", "blend_ms"]),
    "pipeline_3_objects": (["pipeline", "--graph", "several_objects"], ["per_frame_ms", "render_ms"]),
    "render": (["render"], ["per_frame_ms", "per_frame_rgb_ms", "scene.per_frame_ms"]),
}
#: Smallest relative change reported, whatever the spread.
MIN_CHANGE = 0.10


def _get(d: dict, dotted: str):
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return float(d) if isinstance(d, (int, float)) else None


def run_bench(args: list[str]) -> dict:
    """One ``neucomp bench ... --json`` run's figures."""
    exe = str(Path(sys.executable).with_name("neucomp"))
    cmd = [exe if os.path.exists(exe) else "neucomp", "bench", *args, "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def medians(runs: list[dict], keys: list[str]) -> dict:
    """Per figure: ``median`` over the runs and ``spread`` (median absolute deviation / median)."""
    out = {}
    for key in keys:
        values = [v for v in (_get(r, key) for r in runs) if v is not None]
        if not values:
            continue
        med = statistics.median(values)
        mad = statistics.median(abs(v - med) for v in values)
        out[key] = {"median": med, "spread": mad / med if med else 0.0, "runs": values}
    return out


def compare(current: dict, baseline: dict) -> list[tuple]:
    """Rows ``(bench, figure, baseline, now, change, verdict)``; verdict is ``slower``,
    ``faster``, ``same`` or ``new``."""
    rows = []
    for bench, figures in current.items():
        for key, now in figures.items():
            if key.startswith("_"):
                continue
            base = baseline.get(bench, {}).get(key)
            if base is None:
                rows.append((bench, key, None, now["median"], None, "new"))
                continue
            change = now["median"] / base["median"] - 1.0 if base["median"] else 0.0
            threshold = max(MIN_CHANGE, 3.0 * max(now["spread"], base.get("spread", 0.0)))
            verdict = "slower" if change > threshold else "faster" if change < -threshold else "same"
            rows.append((bench, key, base["median"], now["median"], change, verdict))
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Benchmarks against the committed baseline (never fails).")
    p.add_argument("--runs", type=int, default=3, help="runs per benchmark (medians; default 3)")
    p.add_argument("--only", nargs="+", choices=sorted(BENCHES), help="only these benchmarks")
    p.add_argument("--update", action="store_true", help="write the medians as the new baseline")
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error("--runs must be at least 1")
    current = {}
    for name in args.only or BENCHES:
        bench_args, keys = BENCHES[name]
        runs = []
        for k in range(args.runs):
            print(f"{name}: run {k + 1}/{args.runs} …", file=sys.stderr, flush=True)
            runs.append(run_bench(bench_args))
        current[name] = medians(runs, keys)
        current[name]["_load_1min"] = [float(os.getloadavg()[0])]
        probes = [r["speed_probe_ms"] for r in runs if isinstance(r.get("speed_probe_ms"), (int, float))]
        if probes:
            current[name]["_speed_probe_ms"] = statistics.median(probes)
        current[name]["_machine"] = runs[-1].get("machine", "")
    baseline = json.loads(BASELINE.read_text()) if BASELINE.exists() else {}
    print(f"{'benchmark':<20}{'figure':<22}{'baseline':>10}{'now':>10}{'change':>9}  verdict")
    for bench, key, base, now, change, verdict in compare(current, baseline):
        base_s = f"{base:.1f}" if base is not None else "-"
        change_s = f"{100 * change:+.0f} %" if change is not None else "-"
        print(f"{bench:<20}{key:<22}{base_s:>10}{now:>10.1f}{change_s:>9}  {verdict}")
    loads = {b: f["_load_1min"][0] for b, f in current.items()}
    print("1-minute load after each: " + ", ".join(f"{b} {v:.2f}" for b, v in loads.items()))
    probes = [f"{b} {f['_speed_probe_ms']:.1f} ms (baseline "
              + (f"{baseline[b]['_speed_probe_ms']:.1f})" if "_speed_probe_ms" in baseline.get(b, {}) else "-)")
              for b, f in current.items() if "_speed_probe_ms" in f]
    if probes:      # the machine's own speed: a slower probe explains a slower figure
        print("machine speed probe (benchmarks/machine_speed.py, median of the runs): " + ", ".join(probes))
    if args.update:
        BASELINE.parent.mkdir(exist_ok=True)
        merged = dict(baseline)
        merged.update(current)
        tmp = BASELINE.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(merged, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, BASELINE)
        print(f"baseline written: {BASELINE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
