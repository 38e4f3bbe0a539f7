"""Input devices under SDL's dummy video driver: no pad attached -> keyboard fallback, mapping files."""

import os

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

from groundstation.gamepad import (  # noqa: E402
    GamepadInput,
    InputFrame,
    KeyboardInput,
    StickShaping,
    read_mapping_file,
)


def test_without_a_gamepad_open_returns_none_and_the_keyboard_reads_neutral():
    import pygame

    pygame.display.init()
    try:
        pygame.display.set_mode((64, 64))
        assert GamepadInput.open(StickShaping()) is None
        assert KeyboardInput().read() == InputFrame()
    finally:
        pygame.quit()


def test_mapping_file_lines_are_read_and_malformed_ones_refused(tmp_path):
    good = tmp_path / "pads.txt"
    good.write_text("# an example line (made-up GUID)\n"
                    "03000000120c00000500000010010000,Example pad,a:b2,b:b1,x:b3,y:b0,leftshoulder:b4\n\n")
    assert read_mapping_file(good) == [
        "03000000120c00000500000010010000,Example pad,a:b2,b:b1,x:b3,y:b0,leftshoulder:b4,"]
    bad = tmp_path / "bad.txt"
    bad.write_text("not a mapping\n")
    with pytest.raises(ValueError, match="not an SDL mapping"):
        read_mapping_file(bad)
