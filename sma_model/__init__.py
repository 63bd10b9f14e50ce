"""sma_model: the Specialized Mappings Architecture (Rosales, 2002), from silhouette features to pose.

In progress (issue 3). ``features`` turns silhouettes into feature vectors: Hu moments, the
thesis' Alt moments and Agarwal and Triggs' histograms of shape contexts (a k-means codebook with
``fit`` / ``transform``). ``mappings.SpecializedMappings`` holds M one-hidden-layer perceptrons as
one batched torch module, learned by annealed EM (thesis ch. 3; ../shared/DESIGN.md, section 2).
Still to come: the feedback function, inference (mean output, multiple sampling), saving, the
trainer and the benchmarks.
"""
