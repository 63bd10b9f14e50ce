"""trackers: SMA-seeded Condensation with second-order dynamics, its baselines and the comparison tool.

Not built yet: this package will hold the AR(2) dynamics, the particle filter with pluggable
likelihoods and proposals, the baseline trackers and ``python -m trackers.compare``
(see ../shared/DESIGN.md, sections 3 and 4).
"""
