"""Multi-view stereo harness: posed images in (COLMAP / MVSNet cameras), depth maps and fused clouds out.

Imports: volume, data, io, core.

* :mod:`.scene`: camera files + image folder -> checked :class:`~.scene.MVSScene`.
* :mod:`.pipeline`: resizing to the model's multiple, source visibility, one prediction.
* :mod:`.outputs`: depth PFM / 16-bit PNG / colour / confidence / PLY / cam.txt writers.
* :mod:`.fusion`: geometric-consistency fusion of several depth maps into one point cloud.
* :mod:`.reconstruct`: a whole scene, every reference view and the fused cloud (``monsterpp mvs``).

Methods (the MVS model, the plane-sweep baseline, plug-ins) are :mod:`monsterpp.methods`.
"""
