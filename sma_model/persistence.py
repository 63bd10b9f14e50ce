"""Saving and loading a fitted SMA in one file that loading never executes.

The file is a NumPy ``.npz`` read with ``allow_pickle=False``: the model's arrays (map weights,
priors, covariances, scalers), a JSON header (format, version, hyperparameters, histories, the pose
layout) and, optionally, the shape-context codebook's state under ``features/``. Anything wrong
with a file (not an archive, truncated, a missing or misshapen field, another format or version)
is a ``ValueError`` that names the file and the field.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sma_env.checks import covariance_and_cholesky, is_number, is_whole
from sma_model.features import ShapeContextHistogram, moment_features
from sma_model.feedback import LearnedFeedback
from sma_model.mappings import SpecializedMappings
from sma_model.maps import BatchedMaps, LinearMaps, Standardiser

FORMAT, VERSION = "sma-model", 1
_HYPERPARAMETERS = (
    "n_maps", "n_hidden", "max_iter", "m_step_iters", "batch_size", "learning_rate", "temperature",
    "temperature_decay", "tol", "patience", "validation_fraction", "init", "n_init", "min_covar", "optimizer",
    "case", "output_components", "keep_outputs", "selection", "init_scale", "weight_decay", "final_temperature",
)  # fmt: skip
# Files written before a hyperparameter was added load with its default (the names are looked up).
_WEIGHTS = {"mlp": ("w_in", "b_in", "w_out", "b_out"), "linear": ("weight", "bias")}


@dataclass(frozen=True)
class SavedModel:
    """What a model file holds."""

    model: SpecializedMappings
    features: ShapeContextHistogram | None
    feedback: LearnedFeedback | None
    pose_layout: tuple[str, ...] | None
    settings: dict

    def describe(self, silhouettes: np.ndarray) -> np.ndarray:
        """The model's inputs for silhouettes: the features it was trained on.

        Args:
            silhouettes: (n, H, W) or (H, W) silhouettes, uint8 0/255 as the env gives them.

        Returns:
            (n, d_in) float64 features: the codebook's shape-context histograms when the file
            holds a codebook, else Hu and Alt moments when its settings say ``"moments"``
            (as ``python -m sma_model.train`` writes them).

        Raises:
            ValueError: the file holds no codebook and does not say its features are moments, or
                the silhouettes are not a silhouette or a batch of them.
        """
        if self.features is not None:
            return self.features.transform(silhouettes)
        if self.settings.get("features") == "moments":
            return moment_features(silhouettes)
        raise ValueError(
            "this model file holds no shape-context codebook and its settings do not say "
            f"features='moments' (settings: {self.settings}); compute the inputs it was trained on yourself"
        )


def _leads_with_kept_rows(basis: np.ndarray, keep_outputs) -> bool:
    """Whether an output basis starts with the unit rows of ``keep_outputs``, the outputs kept whole."""
    try:
        kept = np.eye(basis.shape[1])[np.asarray(keep_outputs, dtype=np.int64)]
    except (IndexError, TypeError, ValueError):
        return False
    return np.array_equal(basis[: len(kept)], kept)


def _check_settings_match_fit(model: SpecializedMappings) -> None:
    """The settings a file records (and ``load_model`` rebuilds the model from) must be those the
    model was fitted with: one changed after ``fit`` wrote a file that could not be read back."""

    def changed(name: str, fitted: str) -> ValueError:
        return ValueError(
            f"the model's {name} is {getattr(model, name)!r}, but it was fitted with {fitted}: "
            "a setting changed after fit; restore it or fit again before saving"
        )

    basis = model.output_basis_
    if basis is not None and not _leads_with_kept_rows(basis, model.keep_outputs):
        raise changed("keep_outputs", "other outputs kept whole")
    linear = isinstance(model._maps, LinearMaps)
    fitted = {
        "n_maps": len(model.priors_),
        "case": 1 if linear else 2,
        "output_components": None if basis is None else len(basis) - len(model.keep_outputs),
    }
    if not linear:
        fitted["n_hidden"] = model._maps.w_in.shape[2]
    for name, value in fitted.items():
        if getattr(model, name) != value:
            raise changed(name, repr(value))


def save_model(
    path: str | os.PathLike,
    model: SpecializedMappings,
    *,
    features: ShapeContextHistogram | None = None,
    feedback: LearnedFeedback | None = None,
    pose_layout: tuple[str, ...] | None = None,
    settings: dict | None = None,
) -> None:
    """Write a fitted model (and its feature codebook, learned feedback, pose layout and
    free-form JSON settings)."""
    model._check_fitted()
    _check_settings_match_fit(model)
    if feedback is not None:
        if not isinstance(feedback, LearnedFeedback):
            raise ValueError(
                f"only a LearnedFeedback can be saved, got a {type(feedback).__name__} "
                "(a RenderedFeedback's renderer is code, which a model file never holds)"
            )
        if not hasattr(feedback, "network_"):
            raise ValueError("the feedback is not fitted: call fit(poses, features) before saving it")
        if feedback.n_hidden != feedback.network_.w_in.shape[2]:
            raise ValueError(
                f"the feedback's n_hidden is {feedback.n_hidden!r}, its network has {feedback.network_.w_in.shape[2]} "
                "hidden units: a setting changed after fit; restore it or fit again"
            )
        if feedback.n_poses_ != model.n_outputs_:
            raise ValueError(
                f"the feedback takes poses of {feedback.n_poses_} entries, the model outputs {model.n_outputs_}"
            )
        if feedback.n_features_ != model.n_inputs_:
            raise ValueError(f"the feedback gives {feedback.n_features_} features, the model takes {model.n_inputs_}")
    if features is not None:
        if not hasattr(features, "codebook_"):
            raise ValueError("the feature codebook is not fitted: call fit(silhouettes) before saving it")
        if len(features.codebook_) != model.n_inputs_:
            raise ValueError(
                f"the feature codebook gives {len(features.codebook_)} features, the model takes {model.n_inputs_}"
            )
    if pose_layout is not None and len(pose_layout) != model.n_outputs_:
        raise ValueError(f"the pose layout names {len(pose_layout)} entries, the model outputs {model.n_outputs_}")
    header = {
        "format": FORMAT,
        "version": VERSION,
        "hyperparameters": {name: getattr(model, name) for name in _HYPERPARAMETERS},
        "n_inputs": model.n_inputs_,
        "n_outputs": model.n_outputs_,
        "n_iter": model.n_iter_,
        "best_iteration": model.best_iteration_,
        "converged": model.converged_,
        "log_likelihood_history": model.log_likelihood_history_,
        "validation_history": model.validation_history_,
        "pose_layout": list(pose_layout) if pose_layout is not None else None,
        "settings": settings or {},
        "has_features": features is not None,
        "feedback_hidden": None if feedback is None else int(feedback.n_hidden),
    }
    arrays = {
        "priors": model.priors_,
        "covariances": model.covariances_,
        "input_mean": model.input_scaler_.mean,
        "input_scale": model.input_scaler_.scale,
        "output_mean": model.output_scaler_.mean,
        "output_scale": model.output_scaler_.scale,
    }
    if model.output_basis_ is not None:
        arrays["output_basis"] = model.output_basis_
        arrays["explained_variance_ratio"] = model.explained_variance_ratio_
    kind = "linear" if isinstance(model._maps, LinearMaps) else "mlp"
    header["map_kind"] = kind
    arrays |= {name: getattr(model._maps, name).detach().numpy() for name in _WEIGHTS[kind]}
    if features is not None:
        arrays |= {f"features/{key}": np.asarray(value) for key, value in features.get_state().items()}
    if feedback is not None:
        arrays |= {f"feedback/{name}": getattr(feedback.network_, name).detach().numpy() for name in _WEIGHTS["mlp"]}
        arrays |= {
            "feedback/pose_mean": feedback.pose_scaler_.mean, "feedback/pose_scale": feedback.pose_scaler_.scale,
            "feedback/feature_mean": feedback.feature_scaler_.mean,
            "feedback/feature_scale": feedback.feature_scaler_.scale,
            "feedback/noise_covariance": feedback.noise_covariance_,
        }  # fmt: skip
    text = json.dumps(header, default=_plain)  # before the file is touched: a failure leaves it as it was
    temporary = Path(f"{path}.partial")
    try:
        with open(temporary, "wb") as file:
            np.savez(file, header=np.array(text), **arrays)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def _plain(value):
    """JSON for the NumPy scalars and arrays a hyperparameter may hold (``n_maps=np.int64(15)``)."""
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"a {type(value).__name__} cannot be saved in the model file's header")


def load_model(path: str | os.PathLike) -> SavedModel:
    """Read a file written by ``save_model``.

    Raises:
        ValueError: the file is not such a file, or a field is missing or malformed.
        FileNotFoundError: there is no such file.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no model file at {path}")
    try:
        stored = np.load(path, allow_pickle=False)
        if not isinstance(stored, np.lib.npyio.NpzFile):
            raise ValueError(f"a single {type(stored).__name__}, not an archive of named fields")
        with stored:
            contents = {key: stored[key] for key in stored.files}
    except Exception as error:  # a damaged archive fails in many ways (zipfile, the .npy header parser, ...)
        raise ValueError(f"{path}: not a readable SMA model file (a NumPy .npz archive): {error}") from error
    if "header" not in contents:
        raise ValueError(f"{path}: no 'header' field; not a file written by sma_model.save_model")
    try:
        header = json.loads(str(contents["header"]))
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: the 'header' field is not JSON ({error})") from error
    if not isinstance(header, dict):
        raise ValueError(f"{path}: the 'header' field is JSON but not an object: {type(header).__name__}")
    version = header.get("version")
    if header.get("format") != FORMAT or isinstance(version, bool) or version != VERSION:
        raise ValueError(
            f"{path}: expected format {FORMAT!r} version {VERSION}, got {header.get('format')!r} version {version!r}"
        )

    def field(name: str, shape: tuple[int | None, ...]) -> np.ndarray:
        if name not in contents:
            raise ValueError(f"{path}: the field {name!r} is missing")
        try:
            if np.iscomplexobj(contents[name]):
                raise ValueError("complex numbers")
            array = np.asarray(contents[name], dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"{path}: the field {name!r} does not hold numbers ({error})") from None
        if array.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, array.shape)):
            raise ValueError(f"{path}: the field {name!r} has shape {array.shape}, expected {shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{path}: the field {name!r} holds NaN or infinity")
        return array

    def whole(value, name: str) -> int:
        if not is_whole(value, 1):
            raise ValueError(f"{name} = {value!r}: expected a whole number of at least 1")
        return int(value)

    def scale(name: str, size: int) -> np.ndarray:
        array = field(name, (size,))
        if not np.all(array > 0):
            raise ValueError(f"{path}: the field {name!r} holds a scale that is not positive")
        return array

    def positive_definite(name: str, shape: tuple[int, ...]) -> np.ndarray:
        array = field(name, shape)
        for index, matrix in enumerate(array.reshape(-1, *shape[-2:])):
            try:
                covariance_and_cholesky(matrix, "covariance")
            except ValueError as error:
                where = f"matrix {index} of " if array.ndim > 2 else ""
                raise ValueError(f"{path}: {where}the field {name!r}: {error}") from None
        return array

    try:
        params = header["hyperparameters"]
        m, hidden = whole(params["n_maps"], "n_maps"), whole(params["n_hidden"], "n_hidden")
        d_in, d_out = whole(header["n_inputs"], "n_inputs"), whole(header["n_outputs"], "n_outputs")
        model = SpecializedMappings(**{name: params[name] for name in _HYPERPARAMETERS if name in params})
        model._check_parameters()
        k = (
            int(params["output_components"]) + len(params.get("keep_outputs", ()))
            if params.get("output_components")
            else d_out
        )
        layout = header.get("pose_layout")
        layout = None if layout is None else tuple(str(name) for name in layout)
    except (AttributeError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{path}: the header lacks or garbles {error}") from error
    model.output_basis_ = field("output_basis", (k, d_out)) if params.get("output_components") else None
    if model.output_basis_ is not None:
        basis = model.output_basis_
        if not np.allclose(basis @ basis.T, np.eye(k), atol=1e-8):
            raise ValueError(f"{path}: the field 'output_basis' is not {k} orthonormal rows of {d_out} outputs")
        if not _leads_with_kept_rows(basis, model.keep_outputs):
            raise ValueError(f"{path}: the field 'output_basis' does not start with the kept outputs' unit rows")
    if model.output_basis_ is not None and "explained_variance_ratio" in contents:  # files before 2026-12-22 lack it
        ratio = field("explained_variance_ratio", (k - len(model.keep_outputs),))
        if np.any(ratio < 0) or ratio.sum() > 1 + 1e-9:
            raise ValueError(f"{path}: the field 'explained_variance_ratio' is not a set of shares of the variance")
        model.explained_variance_ratio_ = ratio
    kind = header.get("map_kind")
    if kind != {1: "linear", 2: "mlp"}[model.case]:
        raise ValueError(f"{path}: the header's map_kind is {kind!r}, which case={model.case} does not fit")
    if kind == "linear":
        maps = LinearMaps(field("weight", (m, d_in, k)), field("bias", (m, 1, k)))
    elif kind == "mlp":
        maps = BatchedMaps(m, d_in, hidden, k, torch.Generator().manual_seed(0))
        shapes = {"w_in": (m, d_in, hidden), "b_in": (m, 1, hidden), "w_out": (m, hidden, k), "b_out": (m, 1, k)}
        with torch.no_grad():
            for name, shape in shapes.items():
                getattr(maps, name).copy_(torch.from_numpy(field(name, shape)))
    else:
        raise ValueError(f"{path}: the header's map_kind is {kind!r}, expected 'mlp' or 'linear'")
    model._maps = maps
    model.priors_ = field("priors", (m,))
    if np.any(model.priors_ < 0) or abs(model.priors_.sum() - 1) > 1e-6:
        raise ValueError(f"{path}: the priors are not a distribution (they sum to {model.priors_.sum():.6g})")
    model.covariances_ = positive_definite("covariances", (m, k, k))
    model.input_scaler_ = Standardiser(field("input_mean", (d_in,)), scale("input_scale", d_in))
    model.output_scaler_ = Standardiser(field("output_mean", (d_out,)), scale("output_scale", d_out))
    model.n_inputs_, model.n_outputs_ = d_in, d_out
    model.n_iter_, model.best_iteration_ = header.get("n_iter"), header.get("best_iteration")
    model.converged_ = header.get("converged")
    model.log_likelihood_history_ = header.get("log_likelihood_history", [])
    model.validation_history_ = header.get("validation_history", [])
    _check_history(path, model)
    features = None
    if header.get("has_features"):
        state = {key.removeprefix("features/"): value for key, value in contents.items() if key.startswith("features/")}
        try:
            features = ShapeContextHistogram.from_state(state)
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{path}: the feature codebook under 'features/' is malformed: {error}") from error
        if features.n_centres != d_in:
            raise ValueError(
                f"{path}: the feature codebook gives {features.n_centres} features, the model takes {d_in}"
            )
    feedback = None
    if header.get("feedback_hidden") is not None:
        hidden_f = header["feedback_hidden"]
        if not is_whole(hidden_f, 1):
            raise ValueError(f"{path}: the header's feedback_hidden is {hidden_f!r}, expected a positive whole number")
        n_features = len(field("feedback/feature_mean", (None,)))
        if n_features != d_in:
            raise ValueError(f"{path}: the feedback gives {n_features} features, the model takes {d_in}")
        feedback = LearnedFeedback(n_hidden=hidden_f)
        feedback.network_ = BatchedMaps(1, d_out, hidden_f, n_features, torch.Generator().manual_seed(0))
        shapes = {"w_in": (1, d_out, hidden_f), "b_in": (1, 1, hidden_f), "w_out": (1, hidden_f, n_features),
                  "b_out": (1, 1, n_features)}  # fmt: skip
        with torch.no_grad():
            for name, shape in shapes.items():
                getattr(feedback.network_, name).copy_(torch.from_numpy(field(f"feedback/{name}", shape)))
        feedback.pose_scaler_ = Standardiser(field("feedback/pose_mean", (d_out,)), scale("feedback/pose_scale", d_out))
        feedback.feature_scaler_ = Standardiser(
            field("feedback/feature_mean", (n_features,)), scale("feedback/feature_scale", n_features)
        )
        feedback.noise_covariance_ = positive_definite("feedback/noise_covariance", (n_features, n_features))
        feedback.n_poses_, feedback.n_features_ = d_out, n_features
    if layout is not None and len(layout) != d_out:
        raise ValueError(f"{path}: the pose layout names {len(layout)} entries, the model outputs {d_out}")
    settings = header.get("settings", {})
    if not isinstance(settings, dict):
        raise ValueError(f"{path}: the header's settings are a {type(settings).__name__}, expected a JSON object")
    return SavedModel(model, features, feedback, layout, settings)


def _check_history(path, model: SpecializedMappings) -> None:
    """The header's record of the fit: whole iteration counts, a bool, lists of numbers."""
    if not is_whole(model.n_iter_, 0) or not is_whole(model.best_iteration_, 0):
        raise ValueError(
            f"{path}: the header's n_iter and best_iteration are {model.n_iter_!r} and {model.best_iteration_!r}, "
            "expected whole numbers of at least 0"
        )
    if not isinstance(model.converged_, bool):
        raise ValueError(f"{path}: the header's converged is {model.converged_!r}, expected true or false")
    for name in ("log_likelihood_history", "validation_history"):
        values = getattr(model, f"{name}_")
        if not isinstance(values, list) or not all(is_number(v) for v in values):
            raise ValueError(f"{path}: the header's {name} is {values!r:.60}, expected a list of numbers")
