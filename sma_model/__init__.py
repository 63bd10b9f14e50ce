"""sma_model: the Specialized Mappings Architecture (Rosales, 2002), from silhouette features to pose.

In progress (issue 3). ``mappings.SpecializedMappings`` holds M one-hidden-layer perceptrons as one
batched torch module, learned by annealed EM (thesis ch. 3; ../shared/DESIGN.md, section 2).
Still to come: the silhouette features (Hu and Alt moments, histograms of shape contexts), the
feedback function, inference (mean output, multiple sampling), saving and the benchmarks.
"""
