"""Layer 2: the label chain of §III-A (clouds, taxels, contact events, targets, observations,
coverage, training set). Imports ``common`` and ``episodes``."""
