"""monsterpp (the package's facade): the public names, pinned."""

import monsterpp


def test_public_names_are_pinned():
    assert sorted(monsterpp.__all__) == sorted([
        "__version__", "CheckpointError", "InputError", "MonsterConfig", "MonsterError", "RELEASES", "convert_checkpoint",
        "create_model", "load_model", "model_config", "monster_config", "predict", "Predictor", "resolve_weights", "rt_config",
        "save_model", "Stream"])
    for name in monsterpp.__all__:
        assert getattr(monsterpp, name) is not None, name


def test_the_names_are_the_library_functions():
    from monsterpp.inference.oneshot import predict
    from monsterpp.inference.predictor import Predictor
    from monsterpp.models.checkpoints import save_model
    from monsterpp.models.factory import convert_checkpoint, create_model, load_model
    from monsterpp.stream import Stream
    from monsterpp.weights.catalogue import RELEASES, model_config

    assert monsterpp.load_model is load_model and monsterpp.create_model is create_model
    assert monsterpp.convert_checkpoint is convert_checkpoint and monsterpp.save_model is save_model
    assert monsterpp.predict is predict and monsterpp.model_config is model_config
    assert monsterpp.Predictor is Predictor and monsterpp.Stream is Stream
    assert monsterpp.RELEASES is RELEASES and "Mix_all_large.pth" in RELEASES
    assert monsterpp.__version__ == __import__("monsterpp.version").version.__version__


def test_create_model_builds_the_named_variant():
    model = monsterpp.create_model("monsterpp_tiny")
    assert type(model).__name__ == "MonSter" and model.config.encoder == "vitt"
    assert model.supports_confidence is True and model.task == "stereo"


def test_the_console_entry_point_is_cli_main():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "monsterpp"]
    assert ep.value == "monsterpp.cli:main"
    from monsterpp.cli import main

    assert ep.load() is main
