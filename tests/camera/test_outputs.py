"""monsterpp.camera.outputs: what ExtraOptions ask for, and the refusals that name the parameters
(the command line shows them as flags: tests/cli/test_predict_outputs.py)."""

import pytest

from monsterpp.camera.outputs import ExtraOptions, PredictExtras
from monsterpp.errors import InputError


def test_nothing_asked_means_no_extras():
    assert not ExtraOptions().requested and PredictExtras.from_options(ExtraOptions()) is None
    extras = PredictExtras.from_options(ExtraOptions(focal=700.0, baseline=0.12, confidence=True))
    assert extras is not None and extras.geometry and extras.need_conf
    assert set(extras.suffixes) == {"_conf.png", "_conf.pfm", "_depth.pfm", "_depth.png", ".ply"}
    assert PredictExtras.from_options(ExtraOptions(min_confidence=0.5, focal=1.0, baseline=1.0)).need_conf


@pytest.mark.parametrize("options, message", [
    (dict(focal=700.0), "`focal` and `baseline` go together (and `doffs` needs them): give both, or `calib` FILE"),
    (dict(preflight=True, no_preflight=True), "`preflight` and `no_preflight` contradict each other; give one"),
    (dict(max_depth=10.0), "`max_depth` applies to depth and point clouds: it needs `calib` FILE, `focal`/`baseline` "
                           "or `rectify` CALIB"),
    (dict(no_ply=True), "`no_ply` applies to depth and point clouds"),
    (dict(calib_unit="mm"), "`calib_unit` applies to `calib` or `rectify` files"),
    (dict(rectify_alpha=0.5), "`rectify_alpha` applies to `rectify` CALIB"),
])
def test_refusals_name_the_parameters(options, message):
    with pytest.raises(InputError) as e:
        PredictExtras(ExtraOptions(**options))
    assert message in str(e.value)
