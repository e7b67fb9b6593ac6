"""The layout validator that scene-flow trainers' files must pass (`../shared/tools/validate_h5.py`)."""

import subprocess
import sys
from pathlib import Path

VALIDATOR = Path(__file__).resolve().parents[2] / "shared" / "tools" / "validate_h5.py"


def validate_h5(path: Path) -> subprocess.CompletedProcess:
    """Run the validator on a scene file; the shared tools sit beside the repository (CI has them too)."""
    assert VALIDATOR.is_file(), f"the layout validator is missing: expected {VALIDATOR}"
    return subprocess.run([sys.executable, str(VALIDATOR), str(path)], capture_output=True, text=True)
