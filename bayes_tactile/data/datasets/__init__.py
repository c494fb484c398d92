"""Datasets shipped with bayes_tactile (Table 1 of the paper)."""
