"""The paper's tables and figures, rendered from our own closed-loop runs (§IV-C, §V).

Entry point: ``report.render.render_report(trials_df, coverage, out_dir)``, which writes Markdown + CSV + PNG
into ``out_dir``. Inputs:

* ``trials_df``: the per-step trial log of ``rollout.run_trials`` (INTERFACES.md schema),
  all tasks / policies / training seeds concatenated; an optional ``split`` column marks
  ``"primary"`` and ``"heldout"`` runs (no column: everything is primary).
* ``coverage``: label-coverage statistics per task from the label chain, a DataFrame (task
  as index or column) or a ``{task: {column: value}}`` dict with columns ``events,
  events_per_demo, retained, total, percent, demos_covered, peak_below_eta``, or a dict
  ``task -> coverage.label_coverage(...)`` (its column names are accepted); or None.
* ``attention_example`` (optional): one replanning frame of one rollout for the attention
  figure: ``rgb, intrinsics, extrinsic, camera_points, weights, object_position`` and
  optionally ``centroid, peak, time``.

Tables: II (reach and success), per task a stage table (each stage's count with its Wilson
95 % interval and TACIT's two-sided Fisher exact p against each baseline; primary, and held-out
where run), III (tracking slopes with intervals), VI (three-seed controls, counts ordered by
seed; and by seed with intervals and Fisher p), held-out interaction, IV and V (the simulation
benchmark: success per evaluation seed, held-out stage metrics), approach diagnostics (minimum
fingertip distance, failure phases), per task a failure table (failed trials by the last stage
reached and by the paper's categories; primary, and held-out where run), attention
localisation, label coverage. A missing policy, seed or task renders as "—". The stage rules,
categories and statistics are described in ``docs/evaluation.md``. Figures: mean palm-to-object distance over time with
one-standard-error shading, the 150 mm line and the 12 s line; horizontal palm offsets at
closest approach with 150 / 300 mm rings; attention before touch on one rollout; label
coverage.

One idea per module:

* ``config``: ``ReportConfig`` (what the report shows), the display labels, ``MISSING``.
* ``views``: the selections of the per-trial summary every table makes (tasks, split, one cell's count).
* ``paper_tables``: Tables II, III, IV (with the design lines), V, VI, held-out, approach, attention.
* ``stage_tables``: the stage, failure and Table VI-by-seed tables, counts with Wilson intervals and Fisher p.
* ``coverage``: label-coverage input, its table and figure.
* ``learning_curves``: the learning-curve table and figure.
* ``figures``: Fig. 4, distance over time and the offsets at closest approach.
* ``sources``: the Sources table, its notes and the shadow marks (the no-pooling rule).
* ``frames``: the action-frame tables (the paper's absolute joint targets against relative actions, per policy).
* ``render``: ``render_report`` (which tables, in which order, written where), ``markdown_table`` and the
  smoke-test rule (``smoke_test_notices``).

The package itself exports nothing: import from the module that holds a name.
"""
