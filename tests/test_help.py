"""Every flag's help is true to the flag, where a test can read both: the defaults it names, the
choices it lists, the preset it calls the default."""

import argparse
import re

import pytest

from sfjax import config, run

PARSER = run.build_parser()
COMMANDS = next(a for a in PARSER._actions if isinstance(a, argparse._SubParsersAction)).choices
FLAGS = [(name, action) for name, sub in COMMANDS.items() for action in sub._actions
         if action.option_strings and action.dest != "help"]


@pytest.mark.parametrize("command, action", FLAGS, ids=[f"{c} {a.option_strings[0]}" for c, a in FLAGS])
def test_every_flag_says_what_it_does_and_its_named_default_is_its_default(command, action):
    assert action.help and len(action.help) > 10, "no help to speak of"
    named = re.search(r"\(default: ([^)]*)\)", action.help)
    if named and action.default not in (None, False, []):
        assert named.group(1) == str(action.default)
    if action.choices is not None and action.dest != "preset":
        assert all(str(choice) in action.help for choice in action.choices), "a choice its help does not name"
        marked = re.findall(r"(\w+): [^;]*?\(default\)", action.help)  # "bar: a progress bar (default)"
        assert marked in ([], [str(action.default)]), marked


def test_the_preset_help_names_every_preset_its_numbers_and_the_default():
    text = COMMANDS["library"]._option_string_actions["--preset"].help
    for name, preset in config.PRESETS.items():
        steps = config.Config(**preset.library).steps // 1000
        assert f"{name}: {preset.seeds} seeds, {steps}K library steps, {preset.transfer_steps // 1000}K transfer" in text
    default = COMMANDS["library"]._option_string_actions["--preset"].default
    assert re.search(rf"\({default}: [^)]*the default", text)


def test_the_transfer_preset_help_names_what_a_transfer_takes_from_the_preset():
    text = COMMANDS["transfer"]._option_string_actions["--preset"].help
    assert all(f"{name}: {p.transfer_steps // 1000}K" in text for name, p in config.PRESETS.items())
    assert "library steps" not in text and "seeds" in text  # the library's, which the preset does not set
