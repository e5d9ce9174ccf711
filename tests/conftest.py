"""Test-wide environment, set before any test module imports the settings: the fp32 baseline training step
(``TACIT_TRAIN_STEP_OPTION``), so that a test's weights and figures do not depend on which CPU runs it
(``auto`` would time the step and may take bf16 where it is faster). Tests of ``auto`` set it themselves."""
import os

os.environ["TACIT_TRAIN_STEP_OPTION"] = "baseline"
