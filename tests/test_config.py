import pytest

from taskverify.config import Config, config_hash, parse_set_options
from taskverify.errors import InputError


def test_profiles_differ_and_follow_the_paper():
    q, p = Config.profile("quick"), Config.profile("paper")
    assert p.synth.count == 11000 and p.train.regressor_crop == 227
    assert q.train.momentum == p.train.momentum == 0.9
    assert q.train.weight_decay == 5e-4
    assert q.guide.dk == 0.1 and q.guide.observation_variance == 1e-4
    assert q.synth.count < p.synth.count
    with pytest.raises(InputError, match="unknown profile"):
        Config.profile("fast")


def test_hash_is_stable_and_sensitive():
    a = Config.profile("quick")
    assert config_hash(a.train) == config_hash(Config.profile("quick").train)
    b = a.with_overrides({"train.detector_iterations": 7})
    assert config_hash(b.train) != config_hash(a.train)
    assert config_hash(b.record) == config_hash(a.record)
    assert len(config_hash(a.train)) == 16


def test_toml_and_cli_overrides(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(
        'profile = "paper"\nseed = 3\n[train]\ndetector_iterations = 12\n'
        "[extract]\nscales = [1, 1.5]\n"
    )
    cfg = Config.from_toml(p)
    assert cfg.profile_name == "paper" and cfg.seed == 3
    assert cfg.train.detector_iterations == 12 and cfg.train.regressor_crop == 227
    assert cfg.extract.scales == (1.0, 1.5)
    cfg2 = cfg.with_overrides(parse_set_options(["guide.max_steps=9", "train.device=cpu"]))
    assert cfg2.guide.max_steps == 9 and cfg2.train.device == "cpu"


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"train.detector_iterations": "many"}, "integer"),
        ({"train.nope": 1}, "unknown field"),
        ({"bogus.x": 1}, "unknown config section"),
        ({"guide.dk": True}, "number"),
        ({"guide.object_source": "lidar"}, "one of"),
        ({"synth.occlusion_probability": 1.5}, "from 0 to 1"),
        ({"synth.success_fraction": -0.1}, "from 0 to 1"),
        ({"extract.reseed_fraction": 2}, "from 0 to 1"),
        ({"train.threads": 99999999999999999999}, "from 0 to 1024"),
        ({"synth.count": 10**12}, "integer from 1 to"),
        ({"guide.max_step_m": -1}, "from 0.0 to"),
        ({"guide.search_radius_m": 1e300}, "from 0.0 to"),
        ({"status.success_threshold": 5}, "from 0.0 to 1, got 5"),
        ({"guide.dk": 0.0}, "from 1e-06 to 1, got 0.0"),
        ({"record.image_format": ".gif"}, "one of"),
        ({"record.image_format": "jpg"}, "one of"),
        ({"train.optimizer": "lbfgs"}, "one of"),
        ({"train.device": "foo"}, "auto, cpu, cuda"),
    ],
)
def test_bad_overrides(overrides, match):
    with pytest.raises(InputError, match=match):
        Config.profile("quick").with_overrides(overrides)


def test_bad_toml_names_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[train]\ndetector_iterations = 'x'\n")
    with pytest.raises(InputError, match=r"c.toml: train.detector_iterations: expected an int"):
        Config.from_toml(p)
    with pytest.raises(InputError, match="SECTION.FIELD=VALUE"):
        parse_set_options(["novalue"])


def test_every_value_of_both_profiles_passes_the_checks():
    # the checks must refuse typos, never a profile's own settings
    import dataclasses

    for name in ("quick", "paper"):
        cfg = Config.profile(name)
        values = {
            f"{sec.name}.{f.name}": getattr(getattr(cfg, sec.name), f.name)
            for sec in dataclasses.fields(cfg)
            if dataclasses.is_dataclass(getattr(cfg, sec.name))
            for f in dataclasses.fields(getattr(cfg, sec.name))
        }
        values = {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}
        assert cfg.with_overrides(values) == cfg


def test_toml_nested_too_deeply_names_the_file(tmp_path):
    p = tmp_path / "deep.toml"
    p.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(InputError, match="deep.toml: TOML nested too deeply"):
        Config.from_toml(p)
