"""Views of an episode outside the Dagster UI: a Rerun recording (``rerun_episode``). Layer 3 beside
``evaluation``: imports ``common``, ``episodes`` and ``labels`` (tests/test_layers.py).

Nothing here is imported by the rest of the library; ``rerun-sdk`` is the optional extra
``viewer`` and is imported only when a recording is written.
"""
