"""The gamepad layout picture (docs/gamepad.png): each button with its default BTNn_FN function."""

from __future__ import annotations

from pathlib import Path

from onboard.link.button_map import BUTTON_NAMES, default_functions

# (x, y) of each control on a generic SDL game-controller outline, and where its label goes
POS = {
    "DPAD_UP": (-3.2, 0.9), "DPAD_DOWN": (-3.2, -0.5), "DPAD_LEFT": (-3.9, 0.2), "DPAD_RIGHT": (-2.5, 0.2),
    "Y": (3.2, 0.9), "A": (3.2, -0.5), "X": (2.5, 0.2), "B": (3.9, 0.2),
    "BACK": (-0.9, 0.6), "GUIDE": (0.0, 0.2), "START": (0.9, 0.6),
    "LSTICK": (-1.6, -1.3), "RSTICK": (1.6, -1.3),
    "LB": (-3.2, 2.1), "RB": (3.2, 2.1), "LT": (-3.2, 2.8), "RT": (3.2, 2.8),
}
LABEL = {
    "DPAD_UP": (-7.6, 1.5), "DPAD_DOWN": (-7.6, -0.9), "DPAD_LEFT": (-7.6, 0.5), "DPAD_RIGHT": (-7.6, -0.1),
    "Y": (5.6, 1.5), "A": (5.6, -0.9), "X": (5.6, 0.5), "B": (5.6, -0.1),
    "BACK": (-2.3, 1.95), "GUIDE": (-1.5, 2.75), "START": (-0.9, 2.35),
    "LSTICK": (-6.6, -2.4), "RSTICK": (3.0, -2.4),
    "LB": (-7.6, 2.2), "RB": (5.6, 2.2), "LT": (-7.6, 2.9), "RT": (5.6, 2.9),
}
# the preset buttons mean two things, by mode (README, "The gamepad")
MODE_TEXT = {"X": "\n  press (Cartesian/base mode): planned switch\n  hold (joint mode): eq. 1 toward the preset",
             "Y": "\n  press (Cartesian/base mode): planned switch\n  hold (joint mode): eq. 1 toward the preset"}
STICK_TEXT = {"LSTICK": "left stick: x fwd/back, y right/left\n(base mode: x = forward speed)",
              "RSTICK": "right stick: z up/down, r tool yaw\n(base mode: r = turn rate)"}


def draw_gamepad_figure(path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, FancyBboxPatch

    fns = dict(zip(BUTTON_NAMES, default_functions(), strict=False))
    fig, ax = plt.subplots(figsize=(13, 6.5))
    ax.set_xlim(-8, 8.6)
    ax.set_ylim(-4.4, 3.6)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.add_patch(FancyBboxPatch((-4.6, -2.4), 9.2, 4.0, boxstyle="round,pad=0.3,rounding_size=1.4",
                                fc="#e9ecf1", ec="#555"))
    for name, (x, y) in POS.items():
        big = name in ("LSTICK", "RSTICK")
        if name in ("LB", "RB", "LT", "RT"):
            ax.add_patch(FancyBboxPatch((x - 0.7, y - 0.22), 1.4, 0.44, boxstyle="round,pad=0.05",
                                        fc="#c8ccd4", ec="#333"))
        else:
            ax.add_patch(Circle((x, y), 0.75 if big else 0.32, fc="#c8ccd4" if big else "#fafafa", ec="#333"))
        short = {"DPAD_UP": "^", "DPAD_DOWN": "v", "DPAD_LEFT": "<", "DPAD_RIGHT": ">"}.get(name, name)
        ax.text(x, y, short, ha="center", va="center", fontsize=8 if len(short) > 2 else 10, weight="bold")
        lx, ly = LABEL[name]
        bit = BUTTON_NAMES.index(name)
        fn = fns.get(name, "none")
        text = f"{name} (bit {bit}, BTN{bit}_FN): {fn}"
        if name in STICK_TEXT:
            text = STICK_TEXT[name] + f"\nclick (bit {bit}): {fn}"
        text += MODE_TEXT.get(name, "")
        ax.annotate(text, xy=(x, y), xytext=(lx, ly), fontsize=8.5,
                    arrowprops=dict(arrowstyle="-", color="#888", lw=0.7), va="center")
    ax.set_title("Gamepad layout (SDL game-controller order) and default button functions", fontsize=12)
    ax.text(0, -4.3, "hold LB (deadman) to move; functions are parameters BTNn_FN (index in "
            "onboard/teleop/operator_input.py BUTTON_FUNCTIONS)", ha="center", fontsize=8.5, color="#444")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
