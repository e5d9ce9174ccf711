"""Layer 1: the raw episode format (docs/data-format.md) and its validator. Imports ``common`` only."""
