"""The thesis' first system (sec. 4.2): cluster the outputs, then fit one map to each cluster.

A baseline for the SMA's EM and the state it starts from with ``init="outputs"``; it shares
``SpecializedMappings``' hyperparameters, inference and saved form, and replaces only the fit.
"""

from __future__ import annotations

import numpy as np
import torch

from sma_model.kmeans import kmeans
from sma_model.mappings import SpecializedMappings, _Run
from sma_model.maps import BatchedMaps, closed_form_m_step, log_joint_of, mean_log_likelihood


class FirstSystem(SpecializedMappings):
    """The thesis' first system (sec. 4.2): cluster the outputs, then train one map per cluster.

    One E-step (the clustering, hard) and one winner-take-all M-step: each map is fit by L-BFGS,
    for up to ``max_iter`` iterations, to the points of its own cluster only; priors and
    covariances follow from the same hard assignment; ``weight_decay`` adds its penalty to that
    fit as it does to EM's M-steps, each map's weighted by its cluster's share of the points. A
    baseline, and what EM starts from with ``init="outputs"``; with exact M-steps further EM
    iterations could only raise its likelihood (sec. 4.2.7; ours are partial, see
    ``SpecializedMappings``' M-step). Like EM it holds ``validation_fraction`` of the points out;
    here they only choose among ``n_init`` restarts, so with one restart they go unused, as the
    same share does in the SMA and single-MLP rows it is compared with.
    Takes ``SpecializedMappings``' arguments (and ``fit``'s ``cluster_on``, which it clusters instead
    of the outputs); ``init`` is always ``"outputs"`` and ``case`` 2.
    """

    def _check_parameters(self) -> None:
        super()._check_parameters()
        if self.case != 2:
            raise ValueError(f"the first system fits MLP maps (case 2), got case={self.case!r}")
        if self.init != "outputs" or self.optimizer != "lbfgs":
            raise ValueError(
                "the first system clusters the outputs (init='outputs') and fits by L-BFGS (optimizer='lbfgs'), "
                f"got init={self.init!r}, optimizer={self.optimizer!r}"
            )

    def _fit_once(self, x, y, x_held, y_held, rng: np.random.Generator, clustered=None) -> _Run:
        # fit's cluster_on, when given: the thesis clusters the joints' image positions
        data, what = (y, "outputs") if clustered is None else (clustered, "cluster_on rows")
        _, labels, _, _ = kmeans(data, self.n_maps, rng, what=what)
        responsibilities = np.eye(self.n_maps)[labels]
        # each map's decay weighted by its cluster's share of the points, as in EM's M-step
        map_decay = torch.from_numpy(responsibilities.mean(0))
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        maps = BatchedMaps(self.n_maps, x.shape[1], self.n_hidden, y.shape[1], generator, self.init_scale)
        optimiser = torch.optim.LBFGS(maps.parameters(), lr=1.0, max_iter=self.max_iter, line_search_fn="strong_wolfe")
        xt, yt, weights = torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(responsibilities)

        def closure():
            optimiser.zero_grad()
            loss = (weights.T * ((yt[None] - maps(xt)) ** 2).sum(-1)).sum() / len(x)
            if self.weight_decay:
                loss = loss + self.weight_decay * maps.weight_penalty(map_decay)
            loss.backward()
            return loss

        optimiser.step(closure)
        with torch.no_grad():
            predictions = maps(xt).numpy()
        priors, covariances = closed_form_m_step(responsibilities, y, predictions, self.min_covar)
        history = [mean_log_likelihood(log_joint_of(y, predictions, priors, covariances))]
        validation = self._held_out_scores(maps, priors, covariances, x_held, y_held)
        return _Run.last(maps, priors, covariances, history, validation, converged=True)
