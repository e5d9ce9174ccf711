"""Layer 0: utilities every stage uses (atomic writes, shared figures). Imports no other layer."""
