"""The thesis' 1D multiple-function task (sec. 6.1, Table 6.1): one input, three functions of it.

    python -m sma_model.mfa --out report/mfa            # the full 4 x 4 grid of (maps, hidden units)
    python -m sma_model.mfa --maps 7 --hidden 7         # one cell

Data: 750 training and 750 test points, and 750 held-out points for the stopping rules and the
choice among restarts, drawn the same way (sec. 6.1.2); each picks one of three functions at
random and an input uniformly in [0, 1], with no noise (sec. 6.1.1). f1 is the thesis' own; f2
and f3 are ours, of the same form a [cos(w1 x) - cos(w2 x)] + c with other amplitudes and
frequencies (the thesis does not give them): f2 = 0.30 [cos 16x - cos 6x] - 0.25 and
f3 = 0.20 [cos 22x - cos 4x] + 0.10, frequencies near f1's so that, as the thesis says, all
three are about equally complex. On [0, 1] f3 crosses f1 (near x = 0.80 and 0.85) and f2 (near
0.35 and 0.48); f2 stays below f1, 0.15 under it where they come closest.

Score: the test RMSE of the best of the M hypotheses at each test point, i.e. what an ideal
feedback function would pick. Table 6.1 does not say which prediction its RMSE is of; there is no
feedback function in this task, and its log-likelihoods (about 1.9 nats per point for M = 7,
W = 7) fit maps whose errors are of the size of its RMSE. Its "Var(test)" column exceeds the
square of its RMSE in 13 of its 16 cells, which a variance of per-point errors cannot do if the RMSE is
a root mean square; so its "RMSE" may be a mean of per-point absolute errors. We print the mean
absolute error and its variance too (``test_mae``, ``test_abs_var``); our RMSE, never below our
mean absolute error, is the harder one to bring under the thesis' figure.

With two maps for three functions no pair of maps, however flexible, can do better than
``lower_bound_rmse``: at each input the best two values for three function values leave the
closest pair's half-gap on two of them. For our f2 and f3 that bound (0.119) is above every M = 2
cell of Table 6.1, so the thesis' f2 and f3 must lie closer together than ours, and its M = 2 row
cannot be met with these functions.
Writes a plot of the learned maps over the test data and one of the log-likelihood curves, and
prints our table beside the thesis' and, last, a JSON line of the figures.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from sma_env.cli import folder, non_negative_int, positive_int, usage_errors
from sma_model.mappings import ConvergenceWarning, SpecializedMappings
from sma_model.threads import training_threads

# (amplitude, first frequency, second frequency, offset) of a [cos(w1 x) - cos(w2 x)] + c.
FUNCTIONS = ((0.2397, 20.0, 5.0, 0.4377), (0.30, 16.0, 6.0, -0.25), (0.20, 22.0, 4.0, 0.10))

# Two ways to start EM; each cell runs n_init restarts of each and keeps the one whose best of M
# hypotheses has the lowest RMSE on the held-out points. "annealed": responsibilities from k-means
# on (x, y), annealed from T = 10, 20
# L-BFGS iterations per M-step. "steep": no annealing, steeper initial sigmoids spread over the
# inputs, 5 L-BFGS iterations per M-step. Annealing lets maps split into upper and lower envelopes
# that switch functions where the functions cross, a strong local optimum; without it, fewer
# restarts are needed to find one map per function (M = 3), while with M = 7 the annealed scheme
# fits its pieces more closely. "hard" (not run unless named): "annealed" with the temperature
# going on to 0.1, towards the binary ownership of the thesis' low temperatures; on the cells
# that fall short it did worse (docs/sma_model.md).
SCHEMES = {
    "annealed": {"temperature": 10.0, "init_scale": 1.0, "m_step_iters": 20},
    "steep": {"temperature": 1.0, "init_scale": 2.0, "m_step_iters": 5},
    "hard": {"temperature": 10.0, "init_scale": 1.0, "m_step_iters": 20, "final_temperature": 0.1},
}
DEFAULT_SCHEMES = ("annealed", "steep")

# Table 6.1: test RMSE by number of maps (rows) and hidden units (columns).
THESIS_RMSE = {
    2: {3: 0.10420, 5: 0.07427, 7: 0.06800, 9: 0.06333},
    3: {3: 0.06953, 5: 0.04451, 7: 0.02597, 9: 0.01804},
    5: {3: 0.03481, 5: 0.02216, 7: 0.00765, 9: 0.01127},
    7: {3: 0.02137, 5: 0.00870, 7: 0.00562, 9: 0.00881},
}


def function_values(x: np.ndarray, which: np.ndarray) -> np.ndarray:
    """f_which(x) for arrays of inputs and function indices (0, 1, 2)."""
    amplitude, w1, w2, offset = np.array(FUNCTIONS)[np.asarray(which)].T
    return amplitude * (np.cos(w1 * x) - np.cos(w2 * x)) + offset


def make_data(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n (input, output) pairs as in sec. 6.1.1."""
    which = rng.integers(len(FUNCTIONS), size=n)
    x = rng.uniform(0.0, 1.0, size=n)
    return x, function_values(x, which)


def best_hypothesis_errors(model: SpecializedMappings, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(n,) absolute error of the hypothesis closest to each output."""
    hypotheses = model.hypotheses(x)[..., 0]  # (n, M)
    return np.min(np.abs(hypotheses - y[:, None]), axis=1)


def best_hypothesis_rmse(model: SpecializedMappings, x: np.ndarray, y: np.ndarray) -> float:
    """RMSE of the best of the M hypotheses at each point."""
    return float(np.sqrt(np.mean(best_hypothesis_errors(model, x, y) ** 2)))


def lower_bound_rmse(n_maps: int, grid_size: int = 20001) -> float:
    """The least best-of-M RMSE any M functions of x can reach on the three functions (equal odds).

    At each x the best M values for three function values: with M >= 3 all three (0); with two,
    one value on the isolated function and one midway between the closest pair, which leaves
    (gap / 2)^2 on two of the three.
    """
    if n_maps >= len(FUNCTIONS):
        return 0.0
    x = np.linspace(0.0, 1.0, grid_size)
    values = np.sort(np.stack([function_values(x, np.full(grid_size, k)) for k in range(len(FUNCTIONS))]), axis=0)
    if n_maps == 1:
        return float(np.sqrt(np.mean(values.var(axis=0))))
    gap = np.minimum(values[1] - values[0], values[2] - values[1])
    return float(np.sqrt(np.mean(gap**2 / 6)))


def run_cell(
    n_maps: int, n_hidden: int, data, seed: int, schemes: tuple[str, ...] = DEFAULT_SCHEMES, n_init: int = 1, **settings
) -> dict:
    """Fit one (M, W) cell on (train, test, held-out) data: ``n_init`` restarts of each scheme,
    each stopped on the held-out set, and score the restart whose best of M hypotheses has the
    lowest held-out RMSE (so the choice never sees the test points)."""
    (x_train, y_train), (x_test, y_test), (x_held, y_held) = data
    start = time.perf_counter()
    streams = np.random.SeedSequence([seed, n_maps, n_hidden]).spawn(n_init)  # restart r: one stream, every scheme
    best = {}  # scheme -> (held-out RMSE, model) of its best restart so far
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # reported as "converged"
        for scheme in schemes:
            for stream in streams:
                model = SpecializedMappings(
                    n_maps, n_hidden, n_init=1, rng=np.random.default_rng(stream), **{**settings, **SCHEMES[scheme]}
                )
                model.fit(x_train, y_train, validation=(x_held, y_held))
                rmse = best_hypothesis_rmse(model, x_held, y_held)
                if scheme not in best or rmse < best[scheme][0]:
                    best[scheme] = (rmse, model)
    scheme = min(best, key=lambda name: best[name][0])
    held_out_rmse, model = best[scheme]
    test_errors = best_hypothesis_errors(model, x_test, y_test)
    return {
        "maps": n_maps,
        "hidden": n_hidden,
        "test_rmse": float(np.sqrt(np.mean(test_errors**2))),
        "test_mae": float(np.mean(test_errors)),
        "test_abs_var": float(np.var(test_errors)),
        "train_rmse": best_hypothesis_rmse(model, x_train, y_train),
        "held_out_rmse": held_out_rmse,
        "lower_bound_rmse": lower_bound_rmse(n_maps),
        "thesis_rmse": THESIS_RMSE.get(n_maps, {}).get(n_hidden),
        "scheme": scheme,
        "schemes": {  # each scheme's best restart by the held-out RMSE
            name: {"held_out_rmse": rmse, "test_rmse": best_hypothesis_rmse(fit, x_test, y_test)}
            for name, (rmse, fit) in best.items()
        },
        "restarts": n_init,
        "iterations": model.n_iter_,
        "converged": model.converged_,
        "train_log_likelihood": model.log_likelihood(x_train, y_train),
        "seconds": time.perf_counter() - start,
        "model": model,
    }


def _plots(results: list[dict], data, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, (x_test, y_test), *_ = data
    maps = sorted({r["maps"] for r in results})
    hidden = sorted({r["hidden"] for r in results})
    grid = np.linspace(0, 1, 400)
    figure, axes = plt.subplots(len(maps), len(hidden), figsize=(3 * len(hidden), 2.4 * len(maps)), squeeze=False)
    for r in results:
        axis = axes[maps.index(r["maps"]), hidden.index(r["hidden"])]
        axis.scatter(x_test, y_test, s=1, color="black", alpha=0.4)
        axis.plot(grid, r["model"].hypotheses(grid)[..., 0], linewidth=1)
        axis.set_title(f"M={r['maps']} W={r['hidden']}: {r['test_rmse']:.4f}", fontsize=8)
        axis.tick_params(labelsize=6)
    figure.tight_layout()
    maps_path = out / "mfa_maps.png"
    figure.savefig(maps_path, dpi=110)
    plt.close(figure)
    figure, axis = plt.subplots(figsize=(6, 4))
    for r in results:
        axis.plot(r["model"].log_likelihood_history_, linewidth=1, label=f"M={r['maps']} W={r['hidden']}")
    axis.set_xlabel("EM iteration")
    axis.set_ylabel("training log-likelihood per point")
    axis.legend(fontsize=5, ncol=2)
    figure.tight_layout()
    curves_path = out / "mfa_log_likelihood.png"
    figure.savefig(curves_path, dpi=110)
    plt.close(figure)
    return [str(maps_path), str(curves_path)]


@training_threads()
def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m sma_model.mfa", description=__doc__.split("\n")[0])
    parser.add_argument("--maps", type=positive_int, nargs="+", default=[2, 3, 5, 7], help="numbers of maps M")
    parser.add_argument("--hidden", type=positive_int, nargs="+", default=[3, 5, 7, 9], help="hidden units W")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="seed for the data and the models")
    parser.add_argument("--n-init", type=positive_int, default=10, help="EM restarts per cell and scheme")
    parser.add_argument(
        "--schemes",
        nargs="+",
        choices=tuple(SCHEMES),
        default=list(DEFAULT_SCHEMES),
        help="EM schemes among annealed, steep and hard (default: annealed steep)",
    )
    parser.add_argument("--max-iter", type=positive_int, default=200, help="EM iterations at most")
    parser.add_argument("--out", type=folder, default="report/mfa", help="folder for the plots")
    args = parser.parse_args(argv)
    args.maps, args.hidden = list(dict.fromkeys(args.maps)), list(dict.fromkeys(args.hidden))  # each cell once
    args.schemes = list(dict.fromkeys(args.schemes))  # each scheme's restarts once
    out = Path(args.out)
    with usage_errors(parser, "--out"):  # before the fits, not after them
        out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    data = (make_data(750, rng), make_data(750, rng), make_data(750, rng))  # train, test, held out
    settings = dict(n_init=args.n_init, max_iter=args.max_iter, batch_size=750, init="joint")
    schemes = tuple(args.schemes)
    results = [run_cell(m, w, data, args.seed, schemes, **settings) for m in args.maps for w in args.hidden]
    plots = _plots(results, data, out)
    print("test RMSE, ours (thesis):")
    print("M \\ W " + "".join(f"{w:>20}" for w in args.hidden))
    for m in args.maps:
        cells = [r for r in results if r["maps"] == m]
        print(f"{m:<6}" + "".join(f"{r['test_rmse']:>11.5f} ({r['thesis_rmse'] or float('nan'):.5f})" for r in cells))
    compared = [r for r in results if r["thesis_rmse"] is not None]
    figures = {
        "cells": [{k: v for k, v in r.items() if k != "model"} for r in results],
        "best_test_rmse": min(r["test_rmse"] for r in results),
        "cells_at_or_below_thesis": sum(r["test_rmse"] <= r["thesis_rmse"] for r in compared),
        "cells_compared": len(compared),
        "plots": plots,
        "settings": {**settings, "schemes": {name: SCHEMES[name] for name in schemes}},
    }
    print(json.dumps(figures))
    return figures


if __name__ == "__main__":
    main()
