"""The simulated tasks in one import: scene families, placements, scenes, success and stage rules (Paper §IV).

A task is one entry of the task registry (``common.tasks.TaskSpec``): its scene family names what the
simulator builds it with. The parts, each its own module:

- ``families``: the scene families by kind and the registered tasks of each (``TASKS``, ``SINGLE_TASKS``,
  ``PAIR_TASKS``, ``GRID_TASKS``, ``BIMANUAL_TASKS``, ``OBJECT_NAMES``, ``check_task``, ``scene``);
- ``placements``: the demonstrated and held-out placements (``PLACEMENTS``, ``HELDOUT``) and the reset xy;
- ``scene``: the MJCF of every family (``scene_xml``, ``build_model``; the only part that needs MuJoCo);
- ``rules``: the success rules (``endpoint_ok``, ``success_over``, ``handover_success``);
- ``stages``: the stage metrics (``stage_metrics``, ``stage_frames``, ``TASK_STAGES``, ``STAGE_CHAINS``);
- ``surfaces``: distances to the objects' surfaces.

Every part but ``scene`` is pure numpy: the evaluation imports them without MuJoCo; importing this module
imports ``scene`` and so MuJoCo. A new task of an existing family needs nothing here; a new family needs its
entries in each part (docs/simulation.md).
"""
from __future__ import annotations

from tacit_pipeline.sim.families import (  # noqa: F401  (re-exported)
    BIMANUAL_TASKS,
    FIXTURE_TASKS,
    GRID_TASKS,
    OBJECT_NAMES,
    PAIR_TASKS,
    SINGLE_TASKS,
    TASKS,
    check_task,
    n_objects,
    scene,
    task_arms,
)
from tacit_pipeline.sim.placements import (  # noqa: F401  (re-exported)
    HELDOUT,
    OBJECT_HELDOUT,
    OBJECT_POSITIONS,
    PLACEMENTS,
    corner_centre_positions,
    cube_heldout,
    cube_positions,
    fruit_heldout,
    fruit_positions,
    grid_heldout,
    grid_positions,
    handover_placements,
    jittered_xy,
    joint_placements,
    paired_placements,
    placement_xy,
    rest_heights,
)
from tacit_pipeline.sim.rules import (  # noqa: F401  (re-exported)
    cube_base_pose,
    cube_tower,
    endpoint_ok,
    first_confirmed,
    fruit_contained,
    handover_success,
    in_basket,
    jug_bottom_z,
    jug_in_basket,
    peg_bottom_z,
    peg_inserted,
    quasi_static,
    quat_to_mat,
    stacked,
    success_frames,
    success_over,
    success_streak,
    target_xy,
    transfer_frames,
)
from tacit_pipeline.sim.scene import (  # noqa: F401  (re-exported)
    BASKET_BODY,
    FIXTURE_BODY,
    MOVABLE,
    STATIC,
    basket_xml,
    build_model,
    cube_base_xml,
    fixture_xml,
    handover_basket_xml,
    jug_xml,
    moving_fixture_xml,
    object_xml,
    receptacle_xml,
    scene_xml,
)
from tacit_pipeline.sim.stages import (  # noqa: F401  (re-exported)
    BALL_STAGES,
    PEG_STAGES,
    SECURED_STAGES,
    STAGE_CHAINS,
    STAGE_TASKS,
    SUCCESS_STAGES,
    TASK_STAGES,
    ball_stage_frames,
    cube_stages,
    displaced_frames,
    fruit_stages,
    grasp_frames,
    handover_stages,
    peg_grid_stages,
    peg_stage_frames,
    reached_frames,
    sequential_stages,
    stage_frames,
    stage_metrics,
)
from tacit_pipeline.sim.surfaces import (  # noqa: F401  (re-exported)
    nearest_surface_distance,
    surface_distance,
)
