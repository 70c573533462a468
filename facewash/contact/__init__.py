"""Contact between the round brush and the skin (a pipeline stage: numpy, Open3D, Drake).

* :mod:`facewash.contact.skin`: skin surfaces as ray-cast meshes in {B} (the twin's true mesh,
  a mesh of the fused cloud).
* :mod:`facewash.contact.brush`: the brush as straight linear bristles over the disc: per tool
  pose the compression field, the touching patch, the normal force, its centre and torque.
* :mod:`facewash.contact.hydro`: the cross-check against Drake's hydroelastic contact.
* :mod:`facewash.contact.evaluate`: every sample of a plan directory against a skin: force,
  deepest point, touching, keep-out distance of the patch, brushed-patch coverage.
"""
