"""Views of an episode outside the Dagster UI: a Rerun recording (``rerun_episode``).

Nothing here is imported by the rest of the library; ``rerun-sdk`` is the optional extra
``viewer`` and is imported only when a recording is written.
"""
