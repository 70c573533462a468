"""facewash.regions: the fused face cut into anatomical and cleaning regions.

Entry point: ``facewash.regions.pipeline.segment(recon, RegionConfig()) -> FaceRegions``.

- :mod:`.definitions` the 16 anatomical regions and 5 keep-out holes as closed loops of MediaPipe
  Face Mesh landmark indices (they tile the canonical mesh), and the 9 cleaning regions;
- :mod:`.topology` the canonical triangulation and each region's triangles;
- :mod:`.face_frame` the canonical face fitted to the 3D landmarks (fills missing ones);
- :mod:`.cut` the method's per-view polygon fill + z-buffer cut of the cloud;
- :mod:`.curvature` surface variation and quadric mean/Gaussian curvature;
- :mod:`.merge` mean + 1 std thresholds, complex flags, the 9 cleaning regions;
- :mod:`.complexity` the planning-complexity score C;
- :mod:`.pipeline` ``segment`` and ``facewash regions``; outputs via
  :mod:`facewash.io.regions_io`.
"""
