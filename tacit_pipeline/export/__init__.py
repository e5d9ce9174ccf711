"""Layer 3 beside ``evaluation``: copies of our stores in the layouts other tools read (issue 10).
Imports ``common``, ``episodes`` and ``labels``."""
