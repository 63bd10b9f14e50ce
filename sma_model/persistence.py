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
    if not isinstance(model, SpecializedMappings):
        raise TypeError(f"expected a fitted SpecializedMappings to save, got a {type(model).__name__}")
    model._check_fitted()
    _check_settings_match_fit(model)
    model._check_parameters()  # a setting changed since fit to one load_model would refuse
    if settings is not None and not isinstance(settings, dict):
        raise ValueError(f"expected settings as a dict (a JSON object) or None, got a {type(settings).__name__}")
    if isinstance(pose_layout, str):
        raise ValueError(f"expected pose_layout as a sequence of entry names, got the string {pose_layout!r}")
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
    fields = _Fields(path, contents)
    header = _read_header(fields)
    model, layout = _read_model(fields, header)
    features = _read_codebook(fields, header, model.n_inputs_)
    feedback = _read_feedback(fields, header, model.n_inputs_, model.n_outputs_)
    if layout is not None and len(layout) != model.n_outputs_:
        raise ValueError(f"{path}: the pose layout names {len(layout)} entries, the model outputs {model.n_outputs_}")
    settings = header.get("settings", {})
    if not isinstance(settings, dict):
        raise ValueError(f"{path}: the header's settings are a {type(settings).__name__}, expected a JSON object")
    return SavedModel(model, features, feedback, layout, settings)


@dataclass(frozen=True)
class _Fields:
    """A model file's arrays, each read checked: present, real, finite and of the expected shape."""

    path: Path
    contents: dict[str, np.ndarray]

    def __contains__(self, name: str) -> bool:
        return name in self.contents

    def array(self, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
        """The field ``name`` as float64 of ``shape`` (None: any length on that axis)."""
        if name not in self.contents:
            raise ValueError(f"{self.path}: the field {name!r} is missing")
        try:
            if np.iscomplexobj(self.contents[name]):
                raise ValueError("complex numbers")
            array = np.asarray(self.contents[name], dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"{self.path}: the field {name!r} does not hold numbers ({error})") from None
        if array.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, array.shape)):
            raise ValueError(f"{self.path}: the field {name!r} has shape {array.shape}, expected {shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{self.path}: the field {name!r} holds NaN or infinity")
        return array

    def scale(self, name: str, size: int) -> np.ndarray:
        """A standardiser's scales: ``size`` positive numbers."""
        array = self.array(name, (size,))
        if not np.all(array > 0):
            raise ValueError(f"{self.path}: the field {name!r} holds a scale that is not positive")
        return array

    def positive_definite(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A covariance, or a stack of them, each symmetric positive definite."""
        array = self.array(name, shape)
        for index, matrix in enumerate(array.reshape(-1, *shape[-2:])):
            try:
                covariance_and_cholesky(matrix, "covariance")
            except ValueError as error:
                where = f"matrix {index} of " if array.ndim > 2 else ""
                raise ValueError(f"{self.path}: {where}the field {name!r}: {error}") from None
        return array

    def mlp(self, n_maps: int, n_inputs: int, n_hidden: int, n_outputs: int, prefix: str = "") -> BatchedMaps:
        """The stored one-hidden-layer networks of these sizes. The stored weights' shapes are checked
        first, so a header whose sizes were edited is refused before a network of them is built
        (one of 10**9 hidden units would ask for hundreds of gigabytes)."""
        shapes = {
            "w_in": (n_maps, n_inputs, n_hidden),
            "b_in": (n_maps, 1, n_hidden),
            "w_out": (n_maps, n_hidden, n_outputs),
            "b_out": (n_maps, 1, n_outputs),
        }
        stored = {name: self.array(prefix + name, shapes[name]) for name in _WEIGHTS["mlp"]}
        network = BatchedMaps(n_maps, n_inputs, n_hidden, n_outputs, torch.Generator().manual_seed(0))
        with torch.no_grad():
            for name, weights in stored.items():
                getattr(network, name).copy_(torch.from_numpy(weights))
        return network


def _read_header(fields: _Fields) -> dict:
    """The JSON header, of this format and version."""
    path = fields.path
    if "header" not in fields:
        raise ValueError(f"{path}: no 'header' field; not a file written by sma_model.save_model")
    try:
        header = json.loads(str(fields.contents["header"]))
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: the 'header' field is not JSON ({error})") from error
    if not isinstance(header, dict):
        raise ValueError(f"{path}: the 'header' field is JSON but not an object: {type(header).__name__}")
    version = header.get("version")
    if header.get("format") != FORMAT or isinstance(version, bool) or version != VERSION:
        raise ValueError(
            f"{path}: expected format {FORMAT!r} version {VERSION}, got {header.get('format')!r} version {version!r}"
        )
    return header


def _whole(value, name: str) -> int:
    if not is_whole(value, 1):
        raise ValueError(f"{name} = {value!r}: expected a whole number of at least 1")
    return int(value)


def _read_model(fields: _Fields, header: dict) -> tuple[SpecializedMappings, tuple[str, ...] | None]:
    """The fitted ``SpecializedMappings`` and the pose layout the header names."""
    path = fields.path
    try:
        params = header["hyperparameters"]
        m, hidden = _whole(params["n_maps"], "n_maps"), _whole(params["n_hidden"], "n_hidden")
        d_in, d_out = _whole(header["n_inputs"], "n_inputs"), _whole(header["n_outputs"], "n_outputs")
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
    model.output_basis_ = fields.array("output_basis", (k, d_out)) if params.get("output_components") else None
    if model.output_basis_ is not None:
        basis = model.output_basis_
        if not np.allclose(basis @ basis.T, np.eye(k), atol=1e-8):
            raise ValueError(f"{path}: the field 'output_basis' is not {k} orthonormal rows of {d_out} outputs")
        if not _leads_with_kept_rows(basis, model.keep_outputs):
            raise ValueError(f"{path}: the field 'output_basis' does not start with the kept outputs' unit rows")
    if model.output_basis_ is not None and "explained_variance_ratio" in fields:  # files before 2026-12-22 lack it
        ratio = fields.array("explained_variance_ratio", (k - len(model.keep_outputs),))
        if np.any(ratio < 0) or ratio.sum() > 1 + 1e-9:
            raise ValueError(f"{path}: the field 'explained_variance_ratio' is not a set of shares of the variance")
        model.explained_variance_ratio_ = ratio
    kind = header.get("map_kind")
    if kind != {1: "linear", 2: "mlp"}[model.case]:
        raise ValueError(f"{path}: the header's map_kind is {kind!r}, which case={model.case} does not fit")
    if kind == "linear":
        model._maps = LinearMaps(fields.array("weight", (m, d_in, k)), fields.array("bias", (m, 1, k)))
    else:
        model._maps = fields.mlp(m, d_in, hidden, k)
    model.priors_ = fields.array("priors", (m,))
    # Held more tightly than NumPy's Generator.choice holds them (about 1.5e-8), or multiple
    # sampling and sample would refuse priors that loading let through.
    if np.any(model.priors_ < 0) or abs(model.priors_.sum() - 1) > 1e-9:
        raise ValueError(f"{path}: the priors are not a distribution (they sum to {model.priors_.sum():.12g})")
    model.covariances_ = fields.positive_definite("covariances", (m, k, k))
    model.input_scaler_ = Standardiser(fields.array("input_mean", (d_in,)), fields.scale("input_scale", d_in))
    model.output_scaler_ = Standardiser(fields.array("output_mean", (d_out,)), fields.scale("output_scale", d_out))
    model.n_inputs_, model.n_outputs_ = d_in, d_out
    model.n_iter_, model.best_iteration_ = header.get("n_iter"), header.get("best_iteration")
    model.converged_ = header.get("converged")
    model.log_likelihood_history_ = header.get("log_likelihood_history", [])
    model.validation_history_ = header.get("validation_history", [])
    _check_history(path, model)
    return model, layout


def _read_codebook(fields: _Fields, header: dict, d_in: int) -> ShapeContextHistogram | None:
    """The shape-context codebook under ``features/``, if the header says there is one."""
    if not header.get("has_features"):
        return None
    prefix = "features/"
    state = {key.removeprefix(prefix): value for key, value in fields.contents.items() if key.startswith(prefix)}
    try:
        features = ShapeContextHistogram.from_state(state)
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{fields.path}: the feature codebook under 'features/' is malformed: {error}") from error
    if features.n_centres != d_in:
        raise ValueError(
            f"{fields.path}: the feature codebook gives {features.n_centres} features, the model takes {d_in}"
        )
    return features


def _read_feedback(fields: _Fields, header: dict, d_in: int, d_out: int) -> LearnedFeedback | None:
    """The learned feedback under ``feedback/``, if the header gives its hidden units."""
    hidden = header.get("feedback_hidden")
    if hidden is None:
        return None
    path = fields.path
    if not is_whole(hidden, 1):
        raise ValueError(f"{path}: the header's feedback_hidden is {hidden!r}, expected a positive whole number")
    n_features = len(fields.array("feedback/feature_mean", (None,)))
    if n_features != d_in:
        raise ValueError(f"{path}: the feedback gives {n_features} features, the model takes {d_in}")
    feedback = LearnedFeedback(n_hidden=hidden)
    feedback.network_ = fields.mlp(1, d_out, hidden, n_features, prefix="feedback/")
    feedback.pose_scaler_ = Standardiser(
        fields.array("feedback/pose_mean", (d_out,)), fields.scale("feedback/pose_scale", d_out)
    )
    feedback.feature_scaler_ = Standardiser(
        fields.array("feedback/feature_mean", (n_features,)), fields.scale("feedback/feature_scale", n_features)
    )
    feedback.noise_covariance_ = fields.positive_definite("feedback/noise_covariance", (n_features, n_features))
    feedback.n_poses_, feedback.n_features_ = d_out, n_features
    return feedback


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
