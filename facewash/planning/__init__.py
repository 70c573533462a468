"""facewash.planning: per-region cleaning trajectories that are reachable, in one arm
configuration, collision-free, smooth and covering.

Modules: ``config`` (PlanConfig), ``waypoints`` (coverage raster, keep-outs, landmark path),
``normals`` (growing-ball PCA), ``attitude`` (alignment, Slerp bisection, ladder DP),
``interpolation`` (SE(3) splines, bounded sampling), ``joint_trajectory`` (IK helpers),
``trajectory_builder`` (segments, repair), ``timing`` (speed profile), ``verify`` / ``metrics``
(checks and figures), ``head_model`` (the head from the fused cloud for Drake clearance
queries), ``region_planner`` (ours), ``baseline`` (the published method), ``pipeline``
(``plan``: capture -> plan directory) and ``result`` (RegionPlan, PlanResult).
"""
