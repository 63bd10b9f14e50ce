"""The Specialized Mappings Architecture: M maps from inputs to outputs, learned together by EM.

Each map k is a one-hidden-layer perceptron phi_k (sigmoid hidden units, linear outputs) with a
prior lambda_k and an output covariance Sigma_k, so p(y | x, k) = N(y; phi_k(x), Sigma_k)
(thesis ch. 3, case 2; ``case=1`` is case 1, a joint Gaussian mixture over (x, y) whose
conditionals are linear maps, fitted by exact EM). The outputs can be reduced to their leading
principal components first (``output_components``), some kept whole (``keep_outputs``). EM
alternates a log-space E-step (eq. 3.7) whose responsibilities are annealed, r <- r^(1/T)
renormalised with T decaying exponentially (eq. 3.17), and an M-step (eqs. 3.14-3.16): priors
and covariances in closed form, map weights by a few optimiser steps on the
responsibility-weighted, Sigma-whitened squared error over random mini-batches (the partial
M-step), optionally with weight decay. EM stops by the thesis' rules (sec. 6.1.2) on a held-out
set, drawn from the training data or given apart; ``n_init`` restarts are kept by their held-out
or their training log-likelihood. Initial responsibilities come from k-means (``sma_model.kmeans``,
shared with the shape-context codebook) on the outputs, or on other columns given to ``fit``
(``cluster_on``). Inference: the M hypotheses, the mean output chosen by a feedback function,
multiple sampling, the feedback-posterior weighted mean and the weighted sample set of eq. 3.48.
All M maps are one batched torch module; numpy goes in and out.
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass

import numpy as np
import torch

from sma_env.checks import as_generator, is_finite_number, is_number, is_whole
from sma_model.feedback import feedback_costs
from sma_model.kmeans import kmeans
from sma_model.maps import (
    BatchedMaps,
    LinearMaps,
    Standardiser,
    as_2d,
    check_whole_settings,
    closed_form_m_step,
    log_joint_of,
    mean_log_likelihood,
    output_basis,
    softmax,
    unchanged_on_failure,
)


class ConvergenceWarning(UserWarning):
    """EM stopped at ``max_iter`` before its stopping rules were met."""


@dataclass
class _Run:
    """One restart's outcome: the parameters it keeps, its histories and the scores that rank it."""

    maps: torch.nn.Module
    priors: np.ndarray
    covariances: np.ndarray
    history: list[float]  # training mean log-likelihood per iteration
    validation: list[float]  # held-out mean log-likelihood per iteration (empty without a held-out set)
    converged: bool
    score: float  # the held-out log-likelihood of the kept parameters (the training one without a held-out set)
    training_score: float
    best_iteration: int

    @classmethod
    def last(cls, maps, priors, covariances, history, validation, converged: bool) -> _Run:
        """A run that keeps its last parameters."""
        score = validation[-1] if validation else history[-1]
        return cls(maps, priors, covariances, history, validation, converged, score, history[-1], len(history) - 1)


class SpecializedMappings:
    """Specialized maps from features to pose, learned by EM.

    Args:
        n_maps: M, the number of specialized maps.
        n_hidden: hidden units per map.
        max_iter: at most this many EM iterations (the thesis: 200).
        m_step_iters: optimiser iterations per partial M-step (L-BFGS iterations, or Adam steps).
            The thesis takes two or three; here L-BFGS needs about ten to fit body poses (3
            iterations left the mean-output error near 20 degrees where 10 reach 4, on the
            built-in library with 20 output components).
        batch_size: points per M-step, drawn at random each iteration.
        learning_rate: Adam's step size for the map weights (``optimizer="adam"``).
        temperature: initial annealing temperature T_0 (1, with ``final_temperature`` 1, turns annealing off).
        temperature_decay: T_t = max(T_final, T_0 * decay^t).
        final_temperature: T_final, where annealing ends. 1 (the default) ends at EM's own
            responsibilities; below 1 goes on towards binary ownership, as the thesis' schedule
            does at low temperatures (sec. 3.6).
        tol: stop when the training log-likelihood changes by less than this fraction,
            averaged over the last ``patience`` iterations (the thesis: 0.5 %).
        patience: iterations averaged by both stopping rules (the thesis: 10). The held-out rule
            stops when the last ``patience`` held-out log-likelihoods average below the
            ``patience`` before them: a smoothed reading of the thesis' "average change negative
            over the last ten iterations" (which compares the last value with the one ten
            before), so it can stop no sooner than 2 ``patience`` iterations after annealing ends.
            Both rules look only at the iterations since annealing ended.
        validation_fraction: held-out share for the second stopping rule (0 disables it). The
            standardisers and the output components are fitted on every point first, the held-out
            share included, as a preprocessing step before early stopping's split is (the maps
            never train on the held-out points; ``fit(..., validation=...)`` keeps them apart
            altogether).
        init: ``"outputs"`` (cluster the outputs, as the thesis' first system), ``"joint"``
            (cluster inputs and outputs together) or ``"random"`` responsibilities.
        n_init: EM restarts, each from its own initial weights and responsibilities.
        selection: which restart is kept: ``"validation"`` (the best held-out log-likelihood; the
            training one when nothing is held out) or ``"training"`` (the best training
            log-likelihood, as a mixture's restarts are usually chosen).
        init_scale: spread of the maps' initial input weights and hidden biases (1: the hidden
            pre-activations of standardised inputs have standard deviation about 2).
        weight_decay: L2 penalty on the maps' weights (not biases) added to the partial M-step's
            loss, the responsibility-weighted whitened squared error per point (0: none); each
            map's penalty is weighted by its prior lambda_k, as its share of that loss is.
        min_covar: added to each covariance's diagonal (in standardised units; above 0).
        optimizer: ``"lbfgs"`` (with a strong Wolfe line search) or ``"adam"`` for the maps.
        output_components: learn in the span of this many principal components of the
            (standardised) outputs, as the thesis does for body pose; None keeps every output.
        keep_outputs: outputs kept whole beside the components (for a pose, the heading pair
            (0, 1): its two of a hundred dimensions would otherwise fall outside the leading ones).
        case: 2 (the main one: MLP maps, p(y | x, k) Gaussian) or 1 (a Gaussian mixture over
            (x, y) jointly, learned by exact EM; its conditionals are linear maps, eqs. 3.9-3.11).
        rng: seed or generator; the same seed gives the same model.

    Attributes (after ``fit``):
        priors_: (M,) lambda_k. covariances_: (M, k, k) Sigma_k in the maps' own output space:
            the standardised outputs (k = d) or, with ``output_components``, their k components.
        log_likelihood_history_: training log-likelihood (mean per point) per iteration.
        validation_history_: the same on the held-out points. n_iter_, converged_.
        best_iteration_: the iteration whose parameters are kept: after annealing, the best
            held-out log-likelihood (the training one when nothing is held out).
    """

    def __init__(
        self,
        n_maps: int = 15,
        n_hidden: int = 15,
        *,
        max_iter: int = 200,
        m_step_iters: int = 10,
        batch_size: int = 4096,
        learning_rate: float = 0.03,
        temperature: float = 10.0,
        temperature_decay: float = 0.9,
        final_temperature: float = 1.0,
        tol: float = 0.005,
        patience: int = 10,
        validation_fraction: float = 0.1,
        init: str = "outputs",
        n_init: int = 1,
        selection: str = "validation",
        init_scale: float = 1.0,
        weight_decay: float = 0.0,
        min_covar: float = 1e-6,
        optimizer: str = "lbfgs",
        case: int = 2,
        output_components: int | None = None,
        keep_outputs: tuple[int, ...] = (),
        rng: None | int | np.random.Generator = None,
    ) -> None:
        self.output_components = output_components
        self.keep_outputs = keep_outputs
        self.case = case
        self.optimizer = optimizer
        self.n_maps = n_maps
        self.n_hidden = n_hidden
        self.max_iter = max_iter
        self.m_step_iters = m_step_iters
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.temperature = temperature
        self.temperature_decay = temperature_decay
        self.final_temperature = final_temperature
        self.tol = tol
        self.patience = patience
        self.validation_fraction = validation_fraction
        self.init = init
        self.n_init = n_init
        self.selection = selection
        self.init_scale = init_scale
        self.min_covar = min_covar
        self.weight_decay = weight_decay
        self.rng = rng

    # -- fitting ---------------------------------------------------------------------------------

    def _check_parameters(self) -> None:
        check_whole_settings(
            self, ("n_maps", "n_hidden", "max_iter", "m_step_iters", "batch_size", "patience", "n_init")
        )
        numbers = (
            "temperature",
            "temperature_decay",
            "final_temperature",
            "tol",
            "validation_fraction",
            "init_scale",
            "learning_rate",
            "weight_decay",
            "min_covar",
        )
        for name in numbers:
            value = getattr(self, name)
            if not is_number(value):
                raise ValueError(f"{name} must be a number, got {value!r}")
        if not (is_finite_number(self.learning_rate) and self.learning_rate > 0):
            raise ValueError(f"learning_rate must be a finite number above 0, got {self.learning_rate}")
        if not (is_finite_number(self.final_temperature) and 0 < self.final_temperature <= 1):
            raise ValueError(f"final_temperature must be in (0, 1], got {self.final_temperature}")
        if not (is_finite_number(self.temperature) and self.temperature >= 1):
            raise ValueError(f"temperature must be a finite number of at least 1, got {self.temperature}")
        if not (is_finite_number(self.temperature_decay) and 0 < self.temperature_decay <= 1):
            raise ValueError(f"temperature_decay must be in (0, 1], got {self.temperature_decay}")
        if self.temperature_decay == 1 and self.temperature > self.final_temperature:
            raise ValueError(
                f"temperature_decay=1 never cools temperature={self.temperature} to final_temperature="
                f"{self.final_temperature}, so annealing could not end: decay below 1, or start at the final one"
            )
        if not (is_finite_number(self.validation_fraction) and 0 <= self.validation_fraction < 1):
            raise ValueError(f"validation_fraction must be in [0, 1), got {self.validation_fraction}")
        if self.output_components is not None and not is_whole(self.output_components, 1):
            raise ValueError(
                f"output_components must be a positive whole number or None, got {self.output_components!r}"
            )
        if not is_whole(self.case, 1) or self.case not in (1, 2):
            raise ValueError(f"case must be 1 (joint Gaussian mixture) or 2 (MLP maps), got {self.case!r}")
        if self.optimizer not in ("lbfgs", "adam"):
            raise ValueError(f"optimizer must be 'lbfgs' or 'adam', got {self.optimizer!r}")
        if self.init not in ("outputs", "joint", "random"):
            raise ValueError(f"init must be 'outputs', 'joint' or 'random', got {self.init!r}")
        if self.selection not in ("validation", "training"):
            raise ValueError(f"selection must be 'validation' or 'training', got {self.selection!r}")
        if not (is_finite_number(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay must be a finite number, zero or positive, got {self.weight_decay!r}")
        if not (is_finite_number(self.init_scale) and self.init_scale > 0):
            raise ValueError(f"init_scale must be finite and positive, got {self.init_scale!r}")
        if not (is_finite_number(self.min_covar) and self.min_covar > 0):
            # zero would leave a covariance singular: EM's first one (the maps start at no error),
            # and any of a map that owns no point
            raise ValueError(f"min_covar must be finite and above 0, got {self.min_covar!r}")
        if not (is_finite_number(self.tol) and self.tol >= 0):
            raise ValueError(f"tol must be finite and zero or positive, got {self.tol!r}")
        kept = np.asarray(self.keep_outputs)
        if kept.ndim != 1:
            raise ValueError(f"keep_outputs must be a flat sequence of output indices, got {self.keep_outputs!r}")
        if len(kept) and kept.dtype.kind not in "iu":
            raise ValueError(f"keep_outputs must be output indices (whole numbers), got {self.keep_outputs}")
        if len(np.unique(kept)) != len(kept):
            raise ValueError(f"keep_outputs must name each output once, got {self.keep_outputs}")
        if len(kept) and self.output_components is None:
            raise ValueError(
                f"keep_outputs={self.keep_outputs} keeps outputs beside output_components, which is None "
                "(every output is kept whole): set output_components or leave keep_outputs empty"
            )

    def fit(
        self,
        inputs: np.ndarray,
        outputs: np.ndarray,
        *,
        validation: tuple[np.ndarray, np.ndarray] | None = None,
        cluster_on: np.ndarray | None = None,
    ) -> SpecializedMappings:
        """Learn the maps from (n, d_in) inputs and (n, d_out) outputs; returns self.

        Args:
            inputs: (n, d_in) float64 features.
            outputs: (n, d_out) float64 outputs (poses).
            validation: held-out (inputs, outputs) for the second stopping rule and the choice of
                parameters; when given, every training point is trained on and
                ``validation_fraction`` is not used (the thesis draws its held-out data apart,
                sec. 6.1.2).
            cluster_on: (n, k) what ``init="outputs"`` clusters instead of the outputs,
                standardised per column: the thesis clusters the joints' 2D image positions
                (sec. 4.2.2), which puts a body facing the camera and one facing away in different
                clusters, as clustering joint angles does not (``sma_model.train.image_markers``).

        A fit that raises leaves the model as it was (a fitted model stays the fitted model).
        """
        with unchanged_on_failure(self, also=("_maps",)):  # the maps, and every name ending in _
            return self._fit(inputs, outputs, validation, cluster_on)

    def _fit(self, inputs, outputs, validation, cluster_on) -> SpecializedMappings:
        self._check_parameters()
        inputs, outputs = as_2d("inputs", inputs), as_2d("outputs", outputs)
        if len(inputs) != len(outputs):
            raise ValueError(f"expected as many inputs as outputs, got {len(inputs)} and {len(outputs)}")
        if validation is not None:
            if not isinstance(validation, (tuple, list)) or len(validation) != 2:
                raise ValueError("validation must be a pair (inputs, outputs) of held-out arrays")
            held_inputs, held_outputs = (as_2d(f"validation {n}", a) for n, a in zip(("inputs", "outputs"), validation))
            if held_inputs.shape[1] != inputs.shape[1] or held_outputs.shape[1] != outputs.shape[1]:
                raise ValueError(
                    f"expected validation data shaped like the training data ({inputs.shape[1]} inputs, "
                    f"{outputs.shape[1]} outputs), got {held_inputs.shape[1]} and {held_outputs.shape[1]}"
                )
            if len(held_inputs) != len(held_outputs):
                raise ValueError(
                    f"expected as many validation inputs as outputs, got {len(held_inputs)} and {len(held_outputs)}"
                )
        if len(inputs) < 2 * self.n_maps:
            raise ValueError(f"expected at least {2 * self.n_maps} points for {self.n_maps} maps, got {len(inputs)}")
        clustered = None  # what the initial clustering groups, when not the outputs
        if cluster_on is not None:
            if self.init != "outputs":
                raise ValueError(f"cluster_on replaces the outputs of init='outputs', got init={self.init!r}")
            cluster_on = as_2d("cluster_on", cluster_on)
            if len(cluster_on) != len(inputs):
                raise ValueError(f"expected a cluster_on row per input, got {len(cluster_on)} for {len(inputs)}")
            clustered = Standardiser.fit(cluster_on).forward(cluster_on)
        rng = as_generator(self.rng)
        self.input_scaler_ = Standardiser.fit(inputs)
        self.output_scaler_ = Standardiser.fit(outputs)
        x, y = self.input_scaler_.forward(inputs), self.output_scaler_.forward(outputs)
        self.output_basis_ = None  # (k, d_out) rows spanning the outputs the maps learn
        if hasattr(self, "explained_variance_ratio_"):  # a refit without components has none
            del self.explained_variance_ratio_
        if self.output_components is not None:
            self.output_basis_, self.explained_variance_ratio_ = output_basis(
                y, self.output_components, self.keep_outputs
            )
            y = y @ self.output_basis_.T
        if validation is None:
            order = rng.permutation(len(x))
            n_held = int(round(self.validation_fraction * len(x)))
            held, train = order[:n_held], order[n_held:]
            if len(train) < 2 * self.n_maps:
                raise ValueError(
                    f"validation_fraction={self.validation_fraction} leaves {len(train)} of the {len(x)} points "
                    f"to train on; {self.n_maps} maps need at least {2 * self.n_maps}"
                )
            x, y, x_held, y_held = x[train], y[train], x[held], y[held]
            clustered = None if clustered is None else clustered[train]
        else:
            x_held, y_held = self.input_scaler_.forward(held_inputs), self._to_model(held_outputs)
        best, best_score = None, -np.inf
        fit_once = self._fit_joint if self.case == 1 else self._fit_once
        for _ in range(self.n_init):
            run = fit_once(x, y, x_held, y_held, rng, clustered)
            score = run.training_score if self.selection == "training" else run.score
            score = score if np.isfinite(score) else -np.inf  # a diverged run never beats one that did not
            if best is None or score > best_score:
                best, best_score = run, score
        if best_score == -np.inf:
            raise FloatingPointError(
                f"EM diverged in every one of the {self.n_init} restart(s): no finite log-likelihood; "
                "try a larger min_covar or, with optimizer='adam', a smaller learning_rate"
            )
        self._maps = best.maps
        self.priors_ = best.priors
        self.covariances_ = best.covariances
        self.log_likelihood_history_ = best.history
        self.validation_history_ = best.validation
        self.n_iter_ = len(best.history)
        self.best_iteration_ = best.best_iteration
        self.converged_ = best.converged
        self.n_inputs_, self.n_outputs_ = inputs.shape[1], outputs.shape[1]
        if not self.converged_:
            warnings.warn(
                f"EM stopped after max_iter={self.max_iter} iterations without meeting its stopping rules; "
                "raise max_iter or check the data",
                ConvergenceWarning,
                stacklevel=3,
            )
        return self

    def _fit_once(self, x, y, x_held, y_held, rng: np.random.Generator, clustered=None) -> _Run:
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        maps = BatchedMaps(self.n_maps, x.shape[1], self.n_hidden, y.shape[1], generator, self.init_scale)
        optimiser = (
            torch.optim.LBFGS(maps.parameters(), lr=1.0, max_iter=self.m_step_iters, line_search_fn="strong_wolfe")
            if self.optimizer == "lbfgs"
            else torch.optim.Adam(maps.parameters(), lr=self.learning_rate)
        )
        xt, yt = torch.from_numpy(x), torch.from_numpy(y)
        responsibilities = self._initial_responsibilities(x, y, rng, clustered)
        priors, covariances = closed_form_m_step(responsibilities, y, y[None].repeat(self.n_maps, 0), self.min_covar)
        history, validation, converged = [], [], False
        annealed_at = None  # the stopping rules look at the iterations after annealing only
        best = None
        for iteration in range(self.max_iter):
            # Partial M-step for the map weights, against the current responsibilities.
            # Each map's weights appear in its own term only, so without weight decay scaling a
            # term leaves its optimum where it is; scaling every precision to unit mean eigenvalue
            # keeps one map with a tiny covariance from swamping the others' steps (and L-BFGS's
            # curvature estimate). With decay it also sets what the decay is weighed against: each
            # map's error in units of its own covariance's mean scale, not in raw precision.
            # The price: a few shared L-BFGS steps on the scaled sum can raise the unscaled one,
            # so the log-likelihood may fall on some iterations (not a generalised EM step). On the
            # 1D task's kind of data at T = 1 (3 maps, 7 hidden units, 60 iterations, 4 seeds;
            # a review, 2026-12-24) it fell on 4-14 iterations, by up to 0.23 nats a point, and
            # ended at 1.9-2.6; without the scaling it fell on at most one (by under 1e-3) and
            # ended at 1.3-1.5.
            precision = np.linalg.inv(covariances)
            precision *= y.shape[1] / np.trace(precision, axis1=1, axis2=2)[:, None, None]
            precision = torch.from_numpy(precision)
            weights = torch.from_numpy(responsibilities)
            # Map k's term sums over its responsibilities, about lambda_k of the points, so its
            # weight decay is weighted by lambda_k too: every map is held back against its own data
            # as a single map is against all of it. A decay that ignores lambda_k holds each of 15
            # maps about 15 times as hard, which keeps them from specialising (docs/sma_model.md).
            map_decay = torch.from_numpy(np.asarray(priors, dtype=np.float64))
            for _ in range(1 if self.optimizer == "lbfgs" else self.m_step_iters):
                batch = torch.from_numpy(rng.choice(len(x), size=min(self.batch_size, len(x)), replace=False))

                def closure(batch=batch, precision=precision, weights=weights, map_decay=map_decay):
                    errors = yt[batch][None] - maps(xt[batch])  # (M, b, d)
                    whitened = torch.einsum("mbd,mde,mbe->mb", errors, precision, errors)
                    loss = (weights[batch].T * whitened).sum() / len(batch)
                    if self.weight_decay:
                        loss = loss + self.weight_decay * maps.weight_penalty(map_decay)
                    optimiser.zero_grad()
                    loss.backward()
                    return loss

                optimiser.step(closure)
            with torch.no_grad():
                predictions = maps(xt).numpy()
            priors, covariances = closed_form_m_step(responsibilities, y, predictions, self.min_covar)
            # E-step (eq. 3.7), in log space, then annealed (eq. 3.17).
            log_joint = log_joint_of(y, predictions, priors, covariances)
            history.append(mean_log_likelihood(log_joint))
            responsibilities, temperature = self._anneal(log_joint, iteration)
            if len(x_held):
                with torch.no_grad():
                    held = maps(torch.from_numpy(x_held)).numpy()
                held_joint = log_joint_of(y_held, held, priors, covariances)
                validation.append(mean_log_likelihood(held_joint))
            if temperature == self.final_temperature:
                annealed_at = iteration if annealed_at is None else annealed_at
                # Keep the parameters with the best held-out likelihood seen since annealing ended.
                score = validation[-1] if validation else history[-1]
                score = score if np.isfinite(score) else -np.inf  # diverged parameters are never kept
                if best is None or score > best["score"]:
                    best = {
                        "score": score,
                        "training_score": history[-1],
                        "state": copy.deepcopy(maps.state_dict()),
                        "priors": priors,
                        "covariances": covariances,
                        "iteration": iteration,
                    }
                if self._should_stop(history[annealed_at:], validation[annealed_at:]):
                    converged = True
                    break
        if best is None:  # annealing never ended: keep the last parameters
            return _Run.last(maps, priors, covariances, history, validation, converged)
        maps.load_state_dict(best["state"])
        return _Run(
            maps,
            best["priors"],
            best["covariances"],
            history,
            validation,
            converged,
            best["score"],
            best["training_score"],
            best["iteration"],
        )

    def _fit_joint(self, x, y, x_held, y_held, rng: np.random.Generator, clustered=None) -> _Run:
        """Case (1): exact EM for a Gaussian mixture over z = (x, y), then its linear conditionals."""
        z, d_in = np.hstack([x, y]), x.shape[1]
        responsibilities = self._initial_responsibilities(x, y, rng, clustered)
        history, converged, annealed_at = [], False, None
        for iteration in range(self.max_iter):
            totals = responsibilities.sum(axis=0) + 1e-12
            means = responsibilities.T @ z / totals[:, None]  # (M, p)
            centres = np.broadcast_to(means[:, None], (self.n_maps, len(z), z.shape[1]))
            # The same closed form as case (2), with each component's mean as its "prediction".
            priors, covariances = closed_form_m_step(responsibilities, z, centres, self.min_covar)
            log_joint = log_joint_of(z, centres, priors, covariances)
            history.append(mean_log_likelihood(log_joint))
            responsibilities, temperature = self._anneal(log_joint, iteration)
            if temperature == self.final_temperature:
                annealed_at = iteration if annealed_at is None else annealed_at
                if self._should_stop(history[annealed_at:], []):  # as case (2): since annealing ended
                    converged = True
                    break
        # p(y | x, k) = N(mu_y + S_yx S_xx^-1 (x - mu_x), S_yy - S_yx S_xx^-1 S_xy).
        s_xx, s_yx, s_yy = covariances[:, :d_in, :d_in], covariances[:, d_in:, :d_in], covariances[:, d_in:, d_in:]
        gain = np.linalg.solve(s_xx, s_yx.transpose(0, 2, 1)).transpose(0, 2, 1)  # (M, d_out, d_in)
        bias = means[:, d_in:] - np.einsum("moi,mi->mo", gain, means[:, :d_in])
        maps = LinearMaps(gain.transpose(0, 2, 1), bias[:, None])
        conditional = s_yy - gain @ s_yx.transpose(0, 2, 1) + self.min_covar * np.eye(y.shape[1])
        validation = self._held_out_scores(maps, priors, conditional, x_held, y_held)
        return _Run.last(maps, priors, conditional, history, validation, converged)

    def _held_out_scores(self, maps, priors, covariances, x_held, y_held) -> list[float]:
        """[mean held-out log p(y | x)] of fitted parameters, or [] without held-out points.

        The fits that stop on their training likelihood alone (case (1), the first system) use it
        to choose among their ``n_init`` restarts.
        """
        if not len(x_held):
            return []
        with torch.no_grad():
            predictions = maps(torch.from_numpy(x_held)).numpy()
        return [mean_log_likelihood(log_joint_of(y_held, predictions, priors, covariances))]

    def _should_stop(self, history: list[float], validation: list[float]) -> bool:
        k = self.patience
        if len(history) <= k:
            return False
        changes = np.abs(np.diff(history[-k - 1 :])) / np.maximum(np.abs(history[-k - 1 : -1]), 1e-12)
        if changes.mean() < self.tol:
            return True
        # Held-out likelihood falling: the last k iterations average below the k before them.
        return len(validation) >= 2 * k and np.mean(validation[-k:]) < np.mean(validation[-2 * k : -k])

    def _anneal(self, log_joint: np.ndarray, iteration: int) -> tuple[np.ndarray, float]:
        """The E-step's responsibilities from (n, M) log p(y, k | x) at ``iteration``'s temperature
        (eq. 3.17): the posterior r raised to 1/T and renormalised, T = max(T_final, T_0 decay^iteration)."""
        temperature = max(self.final_temperature, self.temperature * self.temperature_decay**iteration)
        return softmax(log_joint / temperature), temperature

    def _initial_responsibilities(
        self, x: np.ndarray, y: np.ndarray, rng: np.random.Generator, clustered: np.ndarray | None = None
    ) -> np.ndarray:
        if self.init == "random":
            return rng.dirichlet(np.ones(self.n_maps), size=len(x))
        if clustered is not None:
            return np.eye(self.n_maps)[kmeans(clustered, self.n_maps, rng, what="cluster_on rows")[1]]
        data = y if self.init == "outputs" else np.hstack([x, y])
        _, labels, _, _ = kmeans(
            data, self.n_maps, rng, what="outputs" if self.init == "outputs" else "(input, output) pairs"
        )
        return np.eye(self.n_maps)[labels]

    # -- inference -------------------------------------------------------------------------------

    def _check_fitted(self) -> None:
        if not hasattr(self, "priors_"):
            raise RuntimeError("this SpecializedMappings is not fitted yet: call fit(inputs, outputs) first")

    def hypotheses(self, inputs: np.ndarray) -> np.ndarray:
        """(n, M, d_out) the output of every map for every input, in output units."""
        self._check_fitted()
        inputs = as_2d("inputs", inputs)
        if inputs.shape[1] != self.n_inputs_:
            raise ValueError(f"expected inputs with {self.n_inputs_} features, got {inputs.shape[1]}")
        return self._from_model(self._model_predictions(inputs))

    def reconstruct(self, outputs: np.ndarray) -> np.ndarray:
        """(n, d_out) outputs as the maps can represent them: through the kept output components
        (``output_components`` plus ``keep_outputs``) and back: the nearest point to them, in
        standardised units, that a map can give. With every component kept, the outputs themselves."""
        self._check_fitted()
        outputs = as_2d("outputs", outputs)
        if outputs.shape[1] != self.n_outputs_:
            raise ValueError(f"expected outputs with {self.n_outputs_} entries, got {outputs.shape[1]}")
        return self._from_model(self._to_model(outputs))

    def _model_predictions(self, inputs: np.ndarray) -> np.ndarray:
        """(n, M, k) map outputs in the space the maps learn (standardised, maybe PCA-reduced)."""
        with torch.no_grad():
            predictions = self._maps(torch.from_numpy(self.input_scaler_.forward(inputs))).numpy()
        return predictions.transpose(1, 0, 2)

    def _from_model(self, values: np.ndarray) -> np.ndarray:
        if self.output_basis_ is not None:
            values = values @ self.output_basis_
        return self.output_scaler_.inverse(values)

    def _to_model(self, outputs: np.ndarray) -> np.ndarray:
        values = self.output_scaler_.forward(outputs)
        return values if self.output_basis_ is None else values @ self.output_basis_.T

    def log_likelihood(self, inputs: np.ndarray, outputs: np.ndarray) -> float:
        """Mean log p(y | x) per point, in the maps' (standardised) output space."""
        self._check_fitted()
        inputs, outputs = as_2d("inputs", inputs), as_2d("outputs", outputs)
        if inputs.shape[1] != self.n_inputs_ or outputs.shape[1] != self.n_outputs_:
            raise ValueError(
                f"expected ({self.n_inputs_} inputs, {self.n_outputs_} outputs) per point as in training, "
                f"got ({inputs.shape[1]}, {outputs.shape[1]})"
            )
        if len(inputs) != len(outputs):
            raise ValueError(f"expected as many inputs as outputs, got {len(inputs)} and {len(outputs)}")
        predictions = self._model_predictions(inputs)
        y = self._to_model(outputs)
        joint = log_joint_of(y, predictions.transpose(1, 0, 2), self.priors_, self.covariances_)
        return mean_log_likelihood(joint)

    # -- inference with feedback ----------------------------------------------------------------

    def predict(self, inputs: np.ndarray, feedback=None, method: str = "mo", n_samples: int = 100, rng=None):
        """Point estimates (n, d_out) of the outputs.

        Args:
            inputs: (n, d_in) features.
            feedback: a fitted feedback function (``transform`` and ``noise_covariance_``).
            method: ``"mo"`` (mean output: the map output whose feedback best explains x),
                ``"ms"`` (multiple sampling: the best of ``n_samples`` draws from the mixture),
                ``"weighted"`` (the M map outputs averaged with weights
                lambda_k N(x; zeta(h_k), Sigma_zeta), their posterior given the feedback) or
                ``"prior"`` (eqs. 3.45-3.46, the input-independent choice; no feedback, for illustration).
            n_samples, rng: for ``"ms"``.
        """
        if method == "prior":
            return self.hypotheses(inputs)[:, self.input_independent_choice()]
        if method not in ("mo", "ms", "weighted"):
            raise ValueError(f"method must be 'mo', 'ms', 'weighted' or 'prior', got {method!r}")
        if feedback is None:
            raise ValueError(f"method {method!r} needs a feedback function (LearnedFeedback or RenderedFeedback)")
        inputs = as_2d("inputs", inputs)
        if method == "ms":
            candidates, _ = self._draw(inputs, n_samples, as_generator(rng))
        else:
            candidates = self.hypotheses(inputs)
        costs = feedback_costs(feedback, inputs, candidates)
        if method == "weighted":
            log_weights = np.log(self.priors_)[None] - 0.5 * costs
            weights = softmax(log_weights)  # (n, M)
            return np.einsum("nm,nmd->nd", weights, candidates)
        return candidates[np.arange(len(inputs)), np.argmin(costs, axis=1)]

    def sample(self, inputs: np.ndarray, feedback, n_samples: int, rng=None):
        """The weighted sample set approximating p(h | x) (eq. 3.48).

        Returns:
            samples (n, S, d_out) drawn from sum_k lambda_k N(phi_k(x), Sigma_k), and
            log_weights (n, S), log N(x; zeta(h_s), Sigma_zeta) normalised so that each row's
            weights sum to one. The trackers seed their particles from their own form of the
            mixture, which can also give its density and whose weights hold the feedback too
            (``trackers.sma.SMAFrontEnd.posterior``), so their first frames' sets are sharper.
        """
        if feedback is None:
            raise ValueError(
                "sample needs a feedback function (LearnedFeedback or RenderedFeedback) to weigh its draws"
            )
        inputs = as_2d("inputs", inputs)
        samples, _ = self._draw(inputs, n_samples, as_generator(rng))
        log_weights = -0.5 * feedback_costs(feedback, inputs, samples)
        log_weights -= np.logaddexp.reduce(log_weights, axis=1, keepdims=True)
        return samples, log_weights

    def _draw(self, inputs: np.ndarray, n_samples: int, rng: np.random.Generator):
        if not is_whole(n_samples, 1):
            raise ValueError(f"n_samples must be a positive whole number, got {n_samples!r}")
        self.hypotheses(inputs[:1])  # checks the model and the inputs
        means = self._model_predictions(inputs)  # (n, M, k) in the maps' own space
        n, _, dim = means.shape
        maps = rng.choice(self.n_maps, size=(n, n_samples), p=self.priors_)
        cholesky = np.linalg.cholesky(self.covariances_)  # (M, d, d)
        noise = rng.standard_normal((n, n_samples, dim))
        for k in range(self.n_maps):  # map by map: a factor per draw would be n x S x d x d floats
            drawn_from = maps == k
            noise[drawn_from] = noise[drawn_from] @ cholesky[k].T
        drawn = means[np.arange(n)[:, None], maps] + noise
        return self._from_model(drawn), maps

    def input_independent_choice(self) -> int:
        """The map chosen without feedback (eq. 3.45): argmax_k log lambda_k - log|Sigma_k| / 2.

        That is the map whose term lambda_k N(h; phi_k(x), Sigma_k) peaks highest: the sharpest
        and most probable. The thesis writes the score without the 1/2 (eq. 3.45) and then as a
        ratio, argmin_k log|Sigma_k| / lambda_k (eq. 3.46), which is not the same choice in
        general (with log|Sigma| = (0.1, 2) and lambda = (0.1, 0.9) the ratio picks map 0, the
        difference map 1) and, with negative log-determinants (standardised units), prefers the
        least probable map; this follows the density.
        """
        self._check_fitted()
        _, log_det = np.linalg.slogdet(self.covariances_)
        return int(np.argmax(np.log(self.priors_) - 0.5 * log_det))
