"""Paths users really have: non-ASCII names, paths through a file, unreadable files."""

from __future__ import annotations

import os

import numpy as np
import pytest

from addon.core.errors import ReaderError
from addon.core.volumes.readers import read_volume


@pytest.mark.parametrize("name", ["объём ü.npy", "体积 データ.npy", "ça va (1).npy"])
def test_non_ascii_paths(tmp_path, name):
    folder = tmp_path / "données é"
    folder.mkdir()
    path = folder / name
    np.save(path, np.arange(24, dtype=np.uint8).reshape(2, 3, 4))
    volume = read_volume(path)
    assert volume.data.shape == (2, 3, 4) and volume.data.dtype == np.uint8


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(ReaderError, match="objet manquant"):
        read_volume(tmp_path / "objet manquant.nii.gz")


def test_a_path_through_a_file_is_refused(tmp_path):
    (tmp_path / "plain.txt").write_text("x")
    with pytest.raises(ReaderError):
        read_volume(tmp_path / "plain.txt" / "volume.npy")


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their permissions")
def test_unreadable_file_is_refused(tmp_path):
    path = tmp_path / "locked.npy"
    np.save(path, np.zeros((2, 2, 2), np.uint8))
    path.chmod(0)
    with pytest.raises(ReaderError, match="locked.npy"):
        read_volume(path)
