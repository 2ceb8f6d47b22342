"""The README's pictures are all made by ``tools/readme_images.sh`` (ADR 003: made, not committed)."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_picture_the_readme_shows_is_made_by_the_script():
    shown = set(re.findall(r"\]\(docs/images/([\w.-]+\.png)\)", (ROOT / "README.md").read_text()))
    script = (ROOT / "tools" / "readme_images.sh").read_text()
    made = set(re.findall(r'"\$out/([\w.-]+\.png)"', script))
    assert shown, "the README shows no picture"
    assert shown <= made, f"pictures the README shows but the script does not make: {sorted(shown - made)}"
