"""Layer 0: what every stage uses (atomic writes, shared figures, protocol values, the task registry).
Imports no other layer."""
