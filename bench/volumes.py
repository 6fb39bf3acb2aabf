"""The volumes ``make bench`` measures: the two real CTs, the three thesis-like samples, Marschner-Lobb.

The real CTs are read from ``../shared/data`` beside the checkout (override with
``VOLRAY_DATA``); a fresh clone without that folder skips them and says so.
The samples are generated (``addon/core/volumes/phantoms.py``), so they exist everywhere.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from addon.core.volumes import phantoms
from addon.core.volumes.volume import Volume

#: The project root (``bench`` is one level down).
ROOT = Path(__file__).resolve().parents[1]

#: What the thesis calls each volume, for the comparison text.
THESIS_ROLE = {"engine_ct": "Engine Block", "abdomen_ct": "Abdomen", "metal_plate": "Metal Plate",
               "engine_like": "Engine Block (sample)", "abdomen_like": "Abdomen (sample)"}

#: The real volumes: name -> path under the data folder.
REAL = {"engine_ct": "engine_ct/engine.npy", "abdomen_ct": "abdomen_ct/abdomen_ct.nii.gz"}

#: The generated samples of Table 1.
SAMPLES = {"metal_plate": phantoms.metal_plate, "engine_like": phantoms.engine_like,
           "abdomen_like": phantoms.abdomen_like}


def data_dir() -> Path:
    """Where the shared volumes live: ``$VOLRAY_DATA`` or ``../shared/data`` beside the checkout."""
    return Path(os.environ.get("VOLRAY_DATA") or ROOT.parent / "shared" / "data")


@dataclass
class BenchVolume:
    """A volume with how it was obtained (``kind`` is ``"real"`` or ``"sample"``)."""

    volume: Volume
    kind: str
    source: str

    @property
    def name(self) -> str:
        return self.volume.name


def load_real(name: str) -> BenchVolume | None:
    """A real CT by name, or ``None`` when the data folder lacks it."""
    from addon.core.volumes.readers import read_volume

    path = data_dir() / REAL[name]
    if not path.exists():
        return None
    volume = read_volume(str(path), name=name)
    return BenchVolume(volume, "real", str(path))


def make_sample(name: str, n: int) -> BenchVolume:
    """A generated sample at edge ``n``."""
    volume = SAMPLES[name](n)
    return BenchVolume(volume, "sample", f"addon.core.volumes.phantoms.{SAMPLES[name].__name__}({n})")


def table_volumes(names: list[str], sample_n: int) -> tuple[list[BenchVolume], list[str]]:
    """The Table 1 volumes in the order given, and a note for each one that is missing."""
    found, missing = [], []
    for name in names:
        if name in REAL:
            bv = load_real(name)
            if bv is None:
                missing.append(f"{name}: {data_dir() / REAL[name]} not found, skipped")
                continue
            found.append(bv)
        else:
            found.append(make_sample(name, sample_n))
    return found, missing
