"""The built-in MuJoCo simulator (layer 2, beside the label chain): scenes, sensors, scripted expert,
closed-loop env. Imports ``common`` and ``episodes``."""
