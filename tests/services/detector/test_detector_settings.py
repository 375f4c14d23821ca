"""settings.py and default.yaml: the shipped values, and one clear error per bad value."""

from __future__ import annotations

import argparse
import dataclasses

import pytest
import yaml

from common import config
from services.detector.settings import DEFAULTS_FILE, DetectorSettings


def test_default_yaml_ships_exactly_the_dataclass_defaults() -> None:
    shipped = yaml.safe_load(DEFAULTS_FILE.read_text())
    fields = {f.name: f for f in dataclasses.fields(DetectorSettings)}
    assert set(shipped) == set(fields), "default.yaml and DetectorSettings must name the same settings"
    defaults = DetectorSettings()
    for name, value in shipped.items():
        expected = getattr(defaults, name)
        loaded = tuple(value) if isinstance(value, list) else value
        assert loaded == expected, f"{name}: default.yaml has {value!r}, the dataclass {expected!r}"


def test_every_setting_has_help() -> None:
    missing = [f.name for f in dataclasses.fields(DetectorSettings) if not f.metadata.get("help")]
    assert missing == []


def test_defaults_are_valid() -> None:
    DetectorSettings().validate()
    loaded = config.load_settings(DetectorSettings, "detector", env={}, defaults_file=DEFAULTS_FILE)
    assert loaded == DetectorSettings()


BAD_SETTINGS = [
    ({"hsv_lower": (50, 80, 100)}, "hsv_lower H=50 is above hsv_upper"),
    ({"hsv_upper": (180, 255, 255)}, "hue 180 outside 0..179"),
    ({"hsv_lower": (20, -1, 100)}, "saturation -1"),
    ({"hsv_upper": (48, 255, 256)}, "value 256"),
    ({"hsv_lower": (20, 80)}, "expected 3 values"),
    ({"hsv_lower2": (170, 100, 100)}, "give both"),
    ({"hsv_lower2": (179, 100, 100), "hsv_upper2": (170, 255, 255)}, "hsv_lower2 H=179 is above hsv_upper2"),
    ({"morph_kernel_px": 4}, "morph_kernel_px: 4 must be odd"),
    ({"morph_kernel_px": 0}, "morph_kernel_px"),
    ({"erode_iterations": -1}, "erode_iterations"),
    ({"canny_low": 200.0, "canny_high": 100.0}, "canny_low/canny_high"),
    ({"canny_low": 0.0}, "canny_low/canny_high"),
    ({"hough_rho_px": 0.0}, "hough_rho_px"),
    ({"hough_theta_deg": 0.0}, "hough_theta_deg"),
    ({"hough_threshold": 0}, "hough_threshold"),
    ({"hough_max_line_gap_px": -1.0}, "hough_max_line_gap_px"),
    ({"kalman_process_var": 0.0}, "kalman_process_var"),
    ({"kalman_measurement_var": -4.0}, "kalman_measurement_var"),
    ({"max_predict_frames": -1}, "max_predict_frames"),
    ({"dead_band_frac": 0.5}, "dead_band_frac"),
    ({"dead_band_frac": 0.0}, "dead_band_frac"),
    ({"end_row_frac": 1.2}, "end_row_frac"),
    ({"end_entry_row_frac": 0.3}, "end_entry_row_frac"),
    ({"end_confirm_frames": 0}, "end_confirm_frames"),
]


@pytest.mark.parametrize(("bad", "message"), BAD_SETTINGS)
def test_bad_settings_are_refused_with_a_message_naming_them(bad: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        dataclasses.replace(DetectorSettings(), **bad).validate()


def test_bad_setting_from_the_environment_is_a_one_line_config_error() -> None:
    env = {"MAVLINE_DETECTOR_MORPH_KERNEL_PX": "4"}
    with pytest.raises(config.ConfigError, match="morph_kernel_px") as error:
        config.load_settings(DetectorSettings, "detector", env=env, defaults_file=DEFAULTS_FILE)
    assert "\n" not in str(error.value)


def test_environment_and_yaml_override_the_defaults(tmp_path) -> None:
    override = tmp_path / "mine.yaml"
    override.write_text("hsv_lower: [22, 90, 120]\nhsv_lower2: [0, 100, 100]\nhsv_upper2: [8, 255, 255]\n")
    parser = argparse.ArgumentParser()
    config.add_settings_arguments(parser, DetectorSettings)
    args = parser.parse_args(["--config", str(override), "--dead-band-frac", "0.2"])
    settings = config.load_settings(DetectorSettings, "detector", args,
                                    env={"MAVLINE_DETECTOR_HOUGH_THRESHOLD": "20"}, defaults_file=DEFAULTS_FILE)
    assert settings.hsv_lower == (22, 90, 120) and settings.hsv_upper2 == (8, 255, 255)
    assert settings.hough_threshold == 20 and settings.dead_band_frac == 0.2
