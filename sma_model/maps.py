"""The pieces the SMA's estimators are built from: M perceptrons (or M affine maps) evaluated as
one batched torch module, per-column standardisation, the mixture's mean log-likelihood and the
softmax of its E-step, the output components (principal directions of the standardised outputs,
beside outputs kept whole) the maps may learn instead of the outputs, EM's closed-form M-step
and log joint, and the checks of inputs
and of whole-number settings the estimators share.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from sma_env.checks import is_whole, real_array


class BatchedMaps(nn.Module):
    """M one-hidden-layer perceptrons evaluated together: (n, d_in) -> (M, n, d_out)."""

    def __init__(
        self,
        n_maps: int,
        n_inputs: int,
        n_hidden: int,
        n_outputs: int,
        generator: torch.Generator,
        init_scale: float = 1.0,
    ):
        super().__init__()
        # Hidden pre-activations of standardised inputs have standard deviation about sqrt(5) * init_scale
        # (2 from the weights, 1 from the bias),
        # so a larger init_scale starts with steeper sigmoids whose steps spread over the inputs.
        scale_in, scale_hidden = 2.0 * init_scale / math.sqrt(n_inputs), 1.0 / math.sqrt(n_hidden)
        self.w_in = nn.Parameter(
            torch.randn(n_maps, n_inputs, n_hidden, generator=generator, dtype=torch.float64) * scale_in
        )
        self.b_in = nn.Parameter(
            torch.randn(n_maps, 1, n_hidden, generator=generator, dtype=torch.float64) * init_scale
        )
        self.w_out = nn.Parameter(
            torch.randn(n_maps, n_hidden, n_outputs, generator=generator, dtype=torch.float64) * scale_hidden
        )
        self.b_out = nn.Parameter(torch.zeros(n_maps, 1, n_outputs, dtype=torch.float64))

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        hidden = torch.sigmoid(torch.einsum("ni,mih->mnh", inputs, self.w_in) + self.b_in)
        return torch.bmm(hidden, self.w_out) + self.b_out

    def weight_penalty(self, map_weights: torch.Tensor | None = None) -> torch.Tensor:
        """The sum of the squared weights (not biases), which weight decay multiplies; with
        ``map_weights`` (M,), each map's sum weighted by its entry."""
        if map_weights is None:
            return (self.w_in**2).sum() + (self.w_out**2).sum()
        per_map = (self.w_in**2).flatten(1).sum(1) + (self.w_out**2).flatten(1).sum(1)
        return (map_weights * per_map).sum()


class LinearMaps(nn.Module):
    """M affine maps evaluated together: (n, d_in) -> (M, n, d_out); case (1)'s conditionals."""

    def __init__(self, weight: np.ndarray, bias: np.ndarray):
        super().__init__()
        self.weight = nn.Parameter(torch.as_tensor(weight, dtype=torch.float64))  # (M, d_in, d_out)
        self.bias = nn.Parameter(torch.as_tensor(bias, dtype=torch.float64))  # (M, 1, d_out)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return torch.einsum("ni,mio->mno", inputs, self.weight) + self.bias


@dataclass
class Standardiser:
    """Per-column standardisation: (data - mean) / scale, a zero scale taken as 1."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, data: np.ndarray) -> Standardiser:
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below, not warned of
            mean, scale = data.mean(axis=0), data.std(axis=0)
        if not (np.isfinite(mean).all() and np.isfinite(scale).all()):
            # float64 overflows on squares past about 1e154: the column would be divided by inf
            raise ValueError(
                f"expected values whose spread float64 can hold, got a column up to {np.abs(data).max():.3g} in "
                "size, whose mean or spread overflows; rescale it"
            )
        return cls(mean, np.where(scale > 1e-12, scale, 1.0))

    def forward(self, data: np.ndarray) -> np.ndarray:
        return (data - self.mean) / self.scale

    def inverse(self, data: np.ndarray) -> np.ndarray:
        return data * self.scale + self.mean


def as_2d(name: str, array: np.ndarray) -> np.ndarray:
    """A finite (n, d) float64 array of real numbers from an (n, d) or (n,) one, n and d at least 1;
    ValueError naming ``name`` otherwise (booleans, text and complex numbers included)."""
    array = real_array(array, name)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2 or 0 in array.shape:
        raise ValueError(f"expected {name} as an (n, d) array with n, d >= 1, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"expected finite {name}, got NaN or infinity")
    return array


@contextlib.contextmanager
def unchanged_on_failure(estimator, also: tuple[str, ...] = ()) -> Iterator[None]:
    """Run a block (a ``fit``) that sets ``estimator``'s learned attributes; if it raises, put them
    back as they were, so that a failed fit leaves a fitted model as it was and an unfitted one
    unfitted. Learned attributes are those whose names end in ``_`` (scikit-learn's convention),
    and the names ``also`` gives (a ``SpecializedMappings``' private ``_maps``)."""

    def learned(name: str) -> bool:
        return name in also or (name.endswith("_") and not name.startswith("__"))

    saved = {name: value for name, value in vars(estimator).items() if learned(name)}
    try:
        yield
    except BaseException:
        for name in [name for name in vars(estimator) if learned(name)]:
            delattr(estimator, name)
        vars(estimator).update(saved)
        raise


def check_whole_settings(estimator, names) -> None:
    """A ValueError unless each of ``estimator``'s settings ``names`` is a whole number of at least 1."""
    for name in names:
        value = getattr(estimator, name)
        if not is_whole(value, 1):
            raise ValueError(f"{name} must be a positive whole number, got {value!r}")


RANK_TOLERANCE = 1e-10  # singular values below this fraction of the largest span no direction


def _output_directions(standardised: np.ndarray, kept: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Singular values and right singular vectors of the centred outputs other than the kept ones,
    and how many of the vectors are directions the outputs span (the rank)."""
    rest = standardised - standardised.mean(axis=0)
    rest[:, kept] = 0.0  # the components span the other outputs only
    _, singular, basis = np.linalg.svd(rest, full_matrices=False)
    return singular, basis, int(np.sum(singular > RANK_TOLERANCE * max(singular[0], 1e-300)))


def output_basis(standardised: np.ndarray, n_components: int, keep_outputs) -> tuple[np.ndarray, np.ndarray]:
    """The rows spanning what the maps learn, and the components' shares of the variance.

    Args:
        standardised: (n, d_out) float64 training outputs, standardised per column.
        n_components: how many principal directions of the outputs other than the kept ones.
        keep_outputs: indices of outputs kept whole (the heading pair, say), not mixed into components.

    Returns:
        basis: (len(keep_outputs) + n_components, d_out) float64, the kept outputs' unit rows, then
            the directions; outputs map to ``outputs @ basis.T`` and back by ``values @ basis``.
        explained_variance_ratio: (n_components,) float64, each component's share of the variance of
            the outputs other than the kept ones.
    """
    d_out = standardised.shape[1]
    if n_components > d_out:
        raise ValueError(f"output_components={n_components} exceeds the {d_out} outputs")
    kept = np.asarray(keep_outputs, dtype=np.int64).reshape(-1)
    if np.any(kept < 0) or np.any(kept >= d_out):
        raise ValueError(f"keep_outputs must index the {d_out} outputs, got {keep_outputs}")
    if n_components + len(kept) > d_out:
        raise ValueError(f"output_components={n_components} plus {len(kept)} kept outputs exceeds the {d_out} outputs")
    singular, directions, rank = _output_directions(standardised, kept)
    if n_components > rank:
        raise ValueError(
            f"output_components={n_components} exceeds the {rank} independent directions "
            f"of the {len(standardised)} training outputs (other than the kept ones); ask for at most {rank}"
        )
    basis = np.vstack([np.eye(d_out)[kept], directions[:n_components]])
    return basis, (singular**2 / np.sum(singular**2))[:n_components]


def output_rank(outputs: np.ndarray, keep_outputs: tuple[int, ...] = ()) -> int:
    """How many output components (``output_components``) ``outputs`` can give besides the kept ones."""
    outputs = as_2d("outputs", outputs)
    kept = np.asarray(keep_outputs, dtype=np.int64)
    return _output_directions(Standardiser.fit(outputs).forward(outputs), kept)[2]


def closed_form_m_step(
    responsibilities: np.ndarray, y: np.ndarray, predictions: np.ndarray, min_covar: float
) -> tuple[np.ndarray, np.ndarray]:
    """The M-step's priors (M,) (eq. 3.15) and covariances (M, d, d) (eq. 3.16, plus ``min_covar``
    on the diagonal) of (n, d) outputs, given (n, M) responsibilities and (M, n, d) predictions."""
    totals = responsibilities.sum(axis=0) + 1e-12
    priors = totals / totals.sum()
    errors = y[None] - predictions  # (M, n, d)
    weighted = errors * responsibilities.T[:, :, None]
    covariances = weighted.transpose(0, 2, 1) @ errors / totals[:, None, None]
    covariances += min_covar * np.eye(y.shape[1])
    return priors, covariances


def log_joint_of(y: np.ndarray, predictions: np.ndarray, priors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """(n, M) log lambda_k + log N(y_i; phi_k(x_i), Sigma_k) of (n, d) outputs and (M, n, d) predictions."""
    d = y.shape[1]
    cholesky = np.linalg.cholesky(covariances)  # (M, d, d)
    errors = y[None] - predictions  # (M, n, d)
    solved = np.linalg.solve(cholesky, errors.transpose(0, 2, 1))  # (M, d, n)
    mahalanobis = np.sum(solved**2, axis=1).T  # (n, M)
    log_det = 2 * np.sum(np.log(np.diagonal(cholesky, axis1=1, axis2=2)), axis=1)
    return np.log(priors) - 0.5 * (mahalanobis + log_det + d * np.log(2 * np.pi))


def mean_log_likelihood(log_joint: np.ndarray) -> float:
    """Mean over points of log sum_k of an (n, M) table of log lambda_k + log N(...)."""
    return float(np.logaddexp.reduce(log_joint, axis=1).mean())


def softmax(logits: np.ndarray) -> np.ndarray:
    """(n, M) rows of weights summing to one from (n, M) logits, computed stably."""
    shifted = logits - logits.max(axis=1, keepdims=True)
    weights = np.exp(shifted)
    return weights / weights.sum(axis=1, keepdims=True)
