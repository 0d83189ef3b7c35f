"""The studies that drive the simulator: the Chapter 3 sweep and its figures, the Monte Carlo
campaigns of Chapter 5, the Chapter 4 reconstructions, the indicator and link-fault studies, the
closed-loop flight with a companion that several of them share, and ``crp demo``."""
