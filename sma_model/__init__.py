"""sma_model: the Specialized Mappings Architecture (Rosales, 2002), from silhouette features to pose.

Not built yet: this package will hold the silhouette features (Hu and Alt moments, histograms of
shape contexts), the M specialized maps learned together by EM, and the feedback function that
scores their hypotheses (see ../shared/DESIGN.md, section 2).
"""
