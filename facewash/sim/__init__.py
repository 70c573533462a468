"""facewash.sim: the digital twin of the cleaning cell.

Modules (plain functions unless noted; none imports ``facewash.systems``):

- :mod:`~facewash.sim.head`: ``generate_head`` -> a textured, metric, closed head (OBJ/MTL/PNG
  in {H}, cached) with the 468 Face Mesh landmarks on its surface;
- :mod:`~facewash.sim.cell_sim`: the cell as a Drake diagram (``add_sim_cell``,
  ``build_trajectory_diagram``): plant + SceneGraph + RenderEngineVtk + RgbdSensor on {C};
- :mod:`~facewash.sim.acquisition`: ``plan_anchor_poses``, ``plan_surround_path`` (also used
  for the real acquisition);
- :mod:`~facewash.sim.noise`: D435-like depth noise, colour noise, calibration errors;
- :mod:`~facewash.sim.recording`: frames -> RealSense recording (``.db3``);
- :mod:`~facewash.sim.simulate`: ``SimConfig``, ``simulate_capture`` and the CLI entry.

The thin LeafSystems (simulated arm, station with the sim/hardware switch) live in
``facewash/systems/sim_arm.py`` and ``facewash/systems/station.py``.
"""
