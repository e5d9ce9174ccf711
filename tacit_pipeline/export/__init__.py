"""Layer 3 beside ``evaluation``: copies of our stores in the layouts other tools read, and the LeRobot
importer. Imports ``common``, ``episodes`` and ``labels`` (tests/test_layers.py)."""
