"""sma_model: the Specialized Mappings Architecture (Rosales, 2002), from silhouette features to pose.

How the pieces connect (thesis ch. 3; ../shared/DESIGN.md, section 2):

- ``features`` turns silhouettes into feature vectors: Hu moments, the thesis' Alt moments and
  Agarwal and Triggs' histograms of shape contexts (a k-means codebook with ``fit`` / ``transform``).
- ``mappings.SpecializedMappings`` holds M one-hidden-layer perceptrons as one batched torch
  module (``maps.BatchedMaps``), learned by annealed EM (log-space E-step, closed-form priors and covariances, a partial
  M-step), with restarts, optional output PCA, case (1) as a joint Gaussian mixture, and the
  thesis' first system as a baseline (``first_system.FirstSystem``). Inference: ``hypotheses``, ``predict``
  (mean output, multiple sampling, the feedback-weighted output, the input-independent choice)
  and ``sample`` (the weighted set of eq. 3.48). Its initial responsibilities and the
  shape-context codebook come from one ``kmeans``.
- ``feedback`` is zeta, pose back to features: learned (``LearnedFeedback``) or rendered through
  the env (``RenderedFeedback``), each with its noise covariance; ``feedback_costs`` scores
  candidate poses against observed features, for inference here and for the trackers.
- ``persistence`` saves and loads a fitted model with its codebook, feedback and pose layout in
  one ``.npz`` that loading never executes.
- ``ridge.RidgeRegressor`` is the paper's linear regressor, its alpha cross-validated (over whole
  clips where it is given them): the benchmark's ridge baseline, and what the trackers' regressors
  build on.
- ``train``, ``mfa``, ``benchmark`` and ``speed`` are the command lines; ``deep.DeepRegressor``, a
  network of far more capacity than the maps, is a diagnosis the benchmark offers (``--deep``);
  ``provenance`` records what a measurement ran on (package versions, CPU, threads).
"""
