"""Pool tracker comparisons that differ only in the kit's training seed.

    python -m trackers.compare ... --out report/k0
    python -m trackers.compare ... --kit-seed 1 --out report/k1
    python -m trackers.across_kits report/k0 report/k1 --out report/across_kits.md

One kit is one draw of everything the trackers learn (the codebook, EM's start, the feedback's
weights...). Retraining it on the same pairs with another seed moves each tracker's error by a few
tenths of a degree, as much as the top trackers differ, so a ranking from one kit can be an
accident of that kit. This command reads the ``results.json`` of several ``trackers.compare``
runs that played the same episodes with kits of different seeds, and writes, per test clip, each
tracker's mean over kits, the standard deviation over kits (ddof 0, of the per-kit means), its
range, and the tracker's rank on each kit; then which tracker was first on every kit, if one was.
The reports must have been written by the same code (the digest in each report's header);
``--any-code`` pools others and the table says so. The last line printed is the JSON summary.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sma_env.checks import is_finite_number, is_whole
from sma_env.cli import output_file, usage_errors
from trackers.report import SEES_TRUTH, tracker_label

POOLED = ("angle_error_deg", "heading_error_deg", "mpjpe_mm", "mpjpe_mirror_mm", "lost_pct")
SINCE = {"heading_error_deg": "2026-12-21"}  # when each was added: pooled only where every report has it
# What must agree between the reports for them to be the same episodes and kits but for the seed,
# and the same multiplier of the SMA's error covariances (--error-scale). (Reports from before
# max_frames was recorded lack it and count as whole episodes; their rows' frame counts, compared
# as well, would tell. Reports from before error_scale was recorded lack it and pool only with each
# other.) The code that wrote them must agree too (meta.environment.code, sma_model.provenance's
# code_digest, recorded since 2026-12-24), unless --any-code says otherwise: reports of 2026-12-22
# record error_scale 1.0 with the SMA's covariances as trained, those of 2026-12-23 the same 1.0 on
# top of the held-out scaling, and only the code tells them apart.
SAME_EPISODES = (
    "train_clips", "train_views", "clips", "seen_fraction", "views", "seeds", "max_frames", "corruption", "particles",
    "error_scale",
)  # fmt: skip
NEEDED = ("settings", "trackers")  # what every report's meta must hold


def read_report(folder) -> dict:
    """A ``trackers.compare`` report's ``results.json``, given its folder (or the file itself)."""
    path = Path(folder)
    if path.is_dir():
        path = path / "results.json"
    try:
        report = json.loads(path.read_text())
    except OSError as error:
        raise ValueError(f"cannot read the report {path}: {error.strerror or error}") from error
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not a report's JSON ({error})") from error
    if not isinstance(report, dict) or not {"meta", "rows"} <= set(report):
        raise ValueError(f"{path} is not a trackers.compare results.json (expected its 'meta' and 'rows')")
    lacking = [key for key in NEEDED if key not in report["meta"]]
    if lacking:
        raise ValueError(f"{path}: its 'meta' lacks {lacking}; expected the report trackers.compare writes")
    seed = report["meta"]["settings"].get("seed")
    if not is_whole(seed, 0):
        raise ValueError(f"{path}: expected the kit's seed as a whole number of 0 or more, got {seed!r}")
    return report


def code_of_report(report: dict) -> str | None:
    """The digest of the code that wrote a report (``sma_model.provenance.code_digest``), or None
    for a report written before it was recorded."""
    environment = report["meta"].get("environment")
    return str(environment["code"]) if isinstance(environment, dict) and "code" in environment else None


def pool(reports: list[dict], any_code: bool = False) -> dict:
    """Per (tracker, clip), the ``POOLED`` figures over the reports' kits, and the winners. A
    figure of ``SINCE`` that some report lacks (one written before it was added) is left out.
    ``any_code`` pools reports written by different code (or by code that did not record its
    digest); the result's ``codes`` lists each report's.

    Raises:
        ValueError: fewer than two reports, reports of other episodes or kit settings, of
            different code (unless ``any_code``), two of one kit seed, different trackers, or a
            row without one of the other figures.
    """
    codes, seeds = _check_comparable(reports, any_code)
    table = _cells(reports, seeds)
    metrics, left_out = _pooled_metrics(table, seeds)
    trackers = reports[0]["meta"]["trackers"]
    contestants = [name for name in trackers if name not in SEES_TRUTH]
    if not contestants:
        raise ValueError(
            f"the reports' trackers {list(trackers)} all see the truth, so none competes: expected reports "
            "with at least one tracker that does not"
        )
    rows, winners = [], {}
    for clip in sorted({clip for _, clip in table}):
        ranks = {name: [] for name in trackers}
        firsts = []
        for k in range(len(reports)):
            order = sorted(contestants, key=lambda name: table[name, clip][k]["angle_error_deg"])
            firsts.append(order[0])
            for name in trackers:
                ranks[name].append(order.index(name) + 1 if name in order else None)
        for name in trackers:
            row = {"tracker": name, "clip": clip}
            for metric in metrics:
                values = np.array([r[metric] for r in table[name, clip]])
                row[metric] = float(values.mean())
                row[f"{metric}_std_over_kits"] = float(values.std())
                if metric == "angle_error_deg":
                    row["angle_error_deg_min"], row["angle_error_deg_max"] = float(values.min()), float(values.max())
            row["ranks"] = ranks[name]
            row["firsts"] = firsts.count(name)
            rows.append(row)
        mine = [r for r in rows if r["clip"] == clip and r["tracker"] in contestants]
        best_mean = min(mine, key=lambda r: r["angle_error_deg"])["tracker"]
        always = firsts[0] if len(set(firsts)) == 1 else None
        winners[clip] = {"best_mean": best_mean, "first_on_every_kit": always, "first_per_kit": firsts}
    return {"kit_seeds": seeds, "codes": codes, "rows": rows, "winners": winners, "left_out": left_out}


def _check_comparable(reports: list[dict], any_code: bool) -> tuple[list, list]:
    """Each report's code and kit seed, once the reports are found to be of one set of episodes,
    kit settings but the seed, trackers and (unless ``any_code``) code, with no seed twice."""
    if len(reports) < 2:
        raise ValueError(f"expected at least two reports to pool, got {len(reports)}")
    codes = [code_of_report(report) for report in reports]
    if None in codes and not any_code:  # one code, or two that neither recorded: nothing tells
        raise ValueError(
            f"the code that wrote the reports is unrecorded in some of them ({', '.join(_code_names(codes))}), so "
            "nothing shows it was one code: rerun them, or pass --any-code to pool them anyway"
        )
    if len(set(codes)) > 1 and not any_code:
        raise ValueError(
            f"the reports were written by different code ({', '.join(_code_names(codes))}; a report's header "
            "names it): rerun them with one version of the code, or pass --any-code to pool them anyway"
        )
    first = reports[0]["meta"]
    for report in reports[1:]:
        meta = report["meta"]
        for key in SAME_EPISODES:
            if meta.get(key) != first.get(key):
                raise ValueError(f"the reports differ in {key!r}: {first.get(key)!r} against {meta.get(key)!r}")
        other = {k: v for k, v in meta["settings"].items() if k != "seed"}
        if other != {k: v for k, v in first["settings"].items() if k != "seed"}:
            raise ValueError(f"the reports' kits differ in more than the seed: {first['settings']} against {other}")
        if sorted(meta["trackers"]) != sorted(first["trackers"]):  # the same trackers, named in any order
            raise ValueError(f"the reports ran other trackers: {first['trackers']} against {meta['trackers']}")
    seeds = [report["meta"]["settings"]["seed"] for report in reports]
    if len(set(seeds)) < len(seeds):
        raise ValueError(f"kit seeds {seeds} repeat: a kit counted twice would understate the spread")
    return codes, seeds


def _cells(reports: list[dict], seeds: list) -> dict[tuple[str, str], list[dict]]:
    """Per (tracker, clip), its row of each report in the reports' order: every report must hold
    the same rows, one per tracker its header names and clip, each scored over the same frames."""
    trackers = reports[0]["meta"]["trackers"]
    clips = sorted({row["clip"] for row in reports[0]["rows"]})
    table = {(r["tracker"], r["clip"]): [] for r in reports[0]["rows"]}
    missing = sorted({(name, clip) for name in trackers for clip in clips} - set(table))
    if missing:
        raise ValueError(
            f"the report of kit seed {seeds[0]} has no row for tracker {missing[0][0]!r} on clip {missing[0][1]!r}, "
            "which its header says it ran; expected the rows trackers.compare writes"
        )
    for report in reports:
        by_key = {(r["tracker"], r["clip"]): r for r in report["rows"]}
        if set(by_key) != set(table):
            raise ValueError("the reports hold different (tracker, clip) rows")
        for key in table:
            frames = [cell.get("frames") for cell in (*table[key], by_key[key])]
            if len(set(frames)) > 1:
                raise ValueError(
                    f"the reports scored tracker {key[0]!r} on clip {key[1]!r} over {frames} frames: "
                    "not the same episodes"
                )
            table[key].append(by_key[key])
    return table


def _pooled_metrics(table: dict[tuple[str, str], list[dict]], seeds: list) -> tuple[list[str], list[str]]:
    """The ``POOLED`` figures every row holds as finite numbers, and those of ``SINCE`` that some
    row lacks (left out); any other figure missing, or a value not a finite number, is an error."""
    metrics, left_out = [], []
    for metric in POOLED:
        lacking = [(key, k) for key, cells in table.items() for k, r in enumerate(cells) if metric not in r]
        if lacking and metric not in SINCE:
            (tracker, clip), k = lacking[0]
            raise ValueError(
                f"the report of kit seed {seeds[k]}: its row for tracker {tracker!r} on clip {clip!r} lacks "
                f"{metric!r}; expected the rows trackers.compare writes"
            )
        (left_out if lacking else metrics).append(metric)
        for key, cells in table.items():
            for k, r in enumerate(cells):
                value = r.get(metric)
                if metric in r and not is_finite_number(value):
                    raise ValueError(
                        f"the report of kit seed {seeds[k]}: its row for tracker {key[0]!r} on clip {key[1]!r} "
                        f"has {metric} = {value!r}; expected a finite number"
                    )
    return metrics, left_out


def write_markdown(path: Path, pooled: dict, meta: dict, sources: list[str]) -> None:
    seeds = pooled["kit_seeds"]
    lines = ["# Tracker comparison across kits", ""]
    lines += [
        f"- reports: {', '.join(sources)}; kit seeds {', '.join(map(str, seeds))}",
        f"- test clips: {', '.join(meta['clips'])}; {meta['views']} viewpoints x {meta['seeds']} seeds per kit; "
        f"corruption: {meta['corruption'] or 'none'}",
        "- each figure: the mean over kits of each kit's mean; ± is the standard deviation over kits (ddof 0); "
        "ranks: the tracker's place by angle error on each kit, in the order of the seeds",
        code_line(pooled["codes"]),
    ]
    lines += [
        f"- {metric} left out: some reports predate it (written before {SINCE[metric]})"
        for metric in pooled["left_out"]
    ]
    lines += [""]
    for clip, won in pooled["winners"].items():
        mine = sorted((r for r in pooled["rows"] if r["clip"] == clip), key=lambda r: r["angle_error_deg"])
        lines += [
            f"## {clip}",
            "",
            "| tracker | angle (deg) | range over kits | heading (deg) | MPJPE (mm) | up to the mirror (mm) | lost (%) "
            "| ranks | first |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in mine:
            ranks = ", ".join("-" if rank is None else str(rank) for rank in r["ranks"])
            heading = (
                f"{r['heading_error_deg']:.1f} ± {r['heading_error_deg_std_over_kits']:.1f}"
                if "heading_error_deg" in r
                else "-"
            )
            lines.append(
                f"| {tracker_label(r['tracker'])} | "
                f"{r['angle_error_deg']:.2f} ± {r['angle_error_deg_std_over_kits']:.2f} | "
                f"{r['angle_error_deg_min']:.2f} - {r['angle_error_deg_max']:.2f} | {heading} | "
                f"{r['mpjpe_mm']:.0f} ± {r['mpjpe_mm_std_over_kits']:.0f} | "
                f"{r['mpjpe_mirror_mm']:.0f} ± {r['mpjpe_mirror_mm_std_over_kits']:.0f} | "
                f"{r['lost_pct']:.1f} ± {r['lost_pct_std_over_kits']:.1f} | {ranks} | {r['firsts']} of {len(seeds)} |"
            )
        lines += ["", verdict(clip, won, len(seeds)), ""]
    path.write_text("\n".join(lines))


def _code_names(codes: list[str | None]) -> list[str]:
    """Each report's code as the messages name it: its digest, or "unrecorded"."""
    return ["unrecorded" if code is None else code for code in codes]


def code_line(codes: list[str | None]) -> str:
    """The markdown line that names the code that wrote the reports."""
    named = _code_names(codes)
    if len(set(named)) == 1 and None not in codes:
        return f"- project code: {named[0]} (every report)"
    if len(set(named)) == 1:
        return "- project code: unrecorded (every report), pooled with --any-code"
    return f"- project code: differs between the reports ({', '.join(named)}), pooled with --any-code"


def verdict(clip: str, won: dict, n_kits: int) -> str:
    if won["first_on_every_kit"]:
        return f"**{clip}**: `{won['first_on_every_kit']}` is first on every one of the {n_kits} kits."
    counts = {name: won["first_per_kit"].count(name) for name in dict.fromkeys(won["first_per_kit"])}
    firsts = ", ".join(f"`{name}` on {count}" for name, count in counts.items())
    return (
        f"**{clip}**: no tracker is first on every kit ({firsts} of {n_kits}); "
        f"`{won['best_mean']}` has the lowest mean over kits."
    )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m trackers.across_kits", description=__doc__.split("\n\n")[0])
    parser.add_argument("reports", nargs="+", help="report folders (or their results.json), one per kit seed")
    parser.add_argument("--out", type=output_file, default=None, help="write the table to this .md file as well")
    parser.add_argument(
        "--any-code", action="store_true", help="pool reports written by different versions of the code"
    )
    args = parser.parse_args(argv)
    if args.out and Path(args.out).suffix != ".md":
        parser.error(f"expected --out to name a .md file, got {args.out!r}")
    with usage_errors(parser):
        reports = [read_report(folder) for folder in args.reports]
        pooled = pool(reports, args.any_code)
    meta = reports[0]["meta"]
    if args.out:
        out = Path(args.out)
        with usage_errors(parser, "--out"):
            out.parent.mkdir(parents=True, exist_ok=True)
        write_markdown(out, pooled, meta, args.reports)
    for clip, won in pooled["winners"].items():
        print(verdict(clip, won, len(reports)))
        for r in sorted((r for r in pooled["rows"] if r["clip"] == clip), key=lambda r: r["angle_error_deg"]):
            print(
                f"  {r['tracker']:<30} {r['angle_error_deg']:6.2f} ± {r['angle_error_deg_std_over_kits']:.2f} deg  "
                f"{r['mpjpe_mm']:4.0f} mm  ranks {r['ranks']}"
            )
    print(json.dumps(pooled))
    return pooled


if __name__ == "__main__":
    main()
