"""facewash: plan safe face-cleaning trajectories for a Realman RM65-6F from eye-in-hand RGB-D.

Stages, one sub-package each (see README "The pipeline"):
``io`` (file formats), ``robot`` (kinematics, cell model, collision), ``sim`` (digital twin),
``perception`` (fused cloud, 3D landmarks), ``regions`` (anatomical and cleaning regions),
``planning`` (trajectories), ``systems`` (Drake LeafSystems), ``hardware`` (RM65 JSON driver),
``viz`` (Meshcat, plots, report). Units are SI (metres, radians, seconds) throughout.
"""

__version__ = "0.1.0"
