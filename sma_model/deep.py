"""A deeper regressor than the thesis' maps, for the benchmark to measure what capacity buys.

The SMA's maps have one hidden layer of sigmoid units each, as the thesis has them. Whether their
error comes from that, or from what the features and the training clips allow, is a question a
much larger network answers: ``DeepRegressor`` is one or more layers of rectified linear units
(or of sigmoids, the maps' kind) fit by Adam to the standardised poses, one network for every
input. It is a diagnosis, not one of the thesis' methods, and nothing but ``sma_model.benchmark``
uses it.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from sma_env.checks import as_generator, is_finite_number
from sma_model.maps import Standardiser, as_2d, check_whole_settings, unchanged_on_failure

ACTIVATIONS = ("relu", "sigmoid")


class DeepRegressor:
    """``n_layers`` hidden layers of ``n_hidden`` units and a linear output, by minibatch Adam.

    Inputs and outputs are standardised per column; the loss is the mean squared error of the
    standardised outputs; the step size falls from ``learning_rate`` to zero along a cosine over
    the epochs.

    Args:
        n_hidden: units per hidden layer.
        n_layers: hidden layers.
        activation: the hidden units, ``"relu"`` (He-initialised) or ``"sigmoid"`` (the maps' kind,
            with weights of variance 1 / fan-in).
        epochs: passes over the training pairs, each in a fresh random order.
        batch_size: pairs per Adam step.
        learning_rate: Adam's initial step size.
        rng: seed or generator. The same int seed gives the same network; a Generator is drawn
            from, so fitting twice with one Generator object gives two networks.

    Attributes (after ``fit``):
        loss_curve_: (epochs,) float64, each epoch's mean squared error of the standardised
            outputs over its minibatches, as they were met (whether the epochs sufficed).
        n_inputs_, n_outputs_: the widths seen in ``fit``.

    Example:
        >>> x = np.linspace(-1, 1, 200)[:, None]
        >>> model = DeepRegressor(32, 2, epochs=100, batch_size=20, rng=0).fit(x, np.abs(x))
        >>> bool(np.abs(model.predict(x) - np.abs(x)).max() < 0.1)
        True
    """

    def __init__(
        self,
        n_hidden: int = 512,
        n_layers: int = 2,
        *,
        epochs: int = 60,
        batch_size: int = 256,
        learning_rate: float = 1e-3,
        activation: str = "relu",
        rng: None | int | np.random.Generator = None,
    ) -> None:
        self.n_hidden = n_hidden
        self.n_layers = n_layers
        self.activation = activation
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.rng = rng

    def _check_parameters(self) -> None:
        check_whole_settings(self, ("n_hidden", "n_layers", "epochs", "batch_size"))
        if not (is_finite_number(self.learning_rate) and self.learning_rate > 0):
            raise ValueError(f"learning_rate must be a finite positive number, got {self.learning_rate!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {self.activation!r}")

    def fit(self, inputs: np.ndarray, outputs: np.ndarray) -> DeepRegressor:
        """Fit to (n, d_in) inputs and (n, d_out) outputs, both finite float arrays; a fit that
        raises leaves the regressor as it was."""
        with unchanged_on_failure(self):
            return self._fit(inputs, outputs)

    def _fit(self, inputs: np.ndarray, outputs: np.ndarray) -> DeepRegressor:
        self._check_parameters()
        x, y = as_2d("inputs", inputs), as_2d("outputs", outputs)
        if len(x) != len(y):
            raise ValueError(f"expected as many inputs as outputs, got {len(x)} and {len(y)}")
        rng = as_generator(self.rng)
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        self.input_scaler_, self.output_scaler_ = Standardiser.fit(x), Standardiser.fit(y)
        xt = torch.from_numpy(self.input_scaler_.forward(x))
        yt = torch.from_numpy(self.output_scaler_.forward(y))
        widths = [x.shape[1]] + [self.n_hidden] * self.n_layers + [y.shape[1]]
        gain, unit = (2.0, nn.ReLU) if self.activation == "relu" else (1.0, nn.Sigmoid)
        layers = []
        for n_in, n_out in zip(widths[:-1], widths[1:]):
            # Built uninitialised (torch's default would draw from its global generator), then
            # initialised from this model's own stream.
            layer = torch.nn.utils.skip_init(nn.Linear, n_in, n_out, dtype=torch.float64)
            with torch.no_grad():
                layer.weight.normal_(0.0, float(np.sqrt(gain / n_in)), generator=generator)
                layer.bias.zero_()
            layers += [layer, unit()]
        network = nn.Sequential(*layers[:-1])  # a linear output
        optimiser = torch.optim.Adam(network.parameters(), lr=self.learning_rate)
        schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, self.epochs)
        losses = []
        for _ in range(self.epochs):
            order = torch.randperm(len(x), generator=generator)
            total = 0.0
            for start in range(0, len(x), self.batch_size):
                batch = order[start : start + self.batch_size]
                loss = ((network(xt[batch]) - yt[batch]) ** 2).mean()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                total += loss.item() * len(batch)
            schedule.step()
            losses.append(total / len(x))
        self.network_ = network
        self.loss_curve_ = np.array(losses)
        self.n_inputs_, self.n_outputs_ = x.shape[1], y.shape[1]
        return self

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """(n, d_out) float64 outputs of (n, d_in) inputs."""
        if not hasattr(self, "network_"):
            raise RuntimeError("this DeepRegressor is not fitted yet: call fit(inputs, outputs) first")
        x = as_2d("inputs", inputs)
        if x.shape[1] != self.n_inputs_:
            raise ValueError(f"expected inputs with {self.n_inputs_} columns, as in fit, got {x.shape[1]}")
        with torch.no_grad():
            standardised = self.network_(torch.from_numpy(self.input_scaler_.forward(x))).numpy()
        return self.output_scaler_.inverse(standardised)
