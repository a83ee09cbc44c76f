"""Multi-view stereo harness: posed images in (COLMAP / MVSNet cameras), depth maps and fused clouds out.

* :mod:`.predictors`: ``--method`` -> predictor (the MVS model through its forward contract, the
  plane-sweep baseline, or a plugged-in callable); the one dispatch shared with ``evaluate``.
* :mod:`.scene`: camera files + image folder -> checked :class:`~.scene.MVSScene`.
* :mod:`.pipeline`: resizing to the model's multiple, source visibility, one prediction.
* :mod:`.outputs`: depth PFM / 16-bit PNG / colour / confidence / PLY / cam.txt writers.
* :mod:`.fusion`: geometric-consistency fusion of several depth maps into one point cloud.
* :mod:`.cli`: ``monsterpp mvs``.
"""
