"""``select(export=...)``: a format the input cannot give is refused as soon as the input is
open, before the selector segments, embeds or clusters anything."""

from __future__ import annotations

import pytest

import conmax3d
from conmax3d.cli import main
from conmax3d.errors import InputError

REFUSED = (
    "this llff input cannot be exported as colmap (add --sfm to build a COLMAP model of the "
    "picks); it can be exported as llff"
)


def _cache_entries(cache) -> set[str]:
    """The cache's entries, less the memo of frames whose decoding was checked (opening the
    input writes it; selection work writes masks, tables and concepts)."""
    if not cache.exists():
        return set()
    return {
        p.relative_to(cache).as_posix()
        for p in cache.rglob("*")
        if p.is_file() and p.relative_to(cache).parts[0] != "verified"
    }


def test_a_format_the_input_cannot_give_is_refused_before_selection(shared_data, tmp_path):
    fern = shared_data / "nerf_llff_data" / "fern"  # LLFF without images.bin: no colmap
    stages: list[str] = []
    cache = tmp_path / "c"
    with pytest.raises(InputError) as err:
        conmax3d.select(
            fern,
            3,
            method="conmax3d",  # the real selector: segments every frame, then clusters
            cache_dir=cache,
            export="colmap",
            progress=lambda stage, done, total: stages.append(stage),
        )
    assert str(err.value) == REFUSED
    # Only opening the input ran: the selector's "frames" and "concepts" stages did not
    # start and it wrote no masks, segment table or concepts into the cache.
    assert set(stages) == {"scan"}
    assert _cache_entries(cache) == set()
    with pytest.raises(InputError, match="--sfm writes sparse/0"):
        conmax3d.select(fern, 3, method="conmax3d", cache_dir=cache, export="llff", sfm=True)
    assert _cache_entries(cache) == set()


def test_cli_refuses_the_format_before_selection(shared_data, tmp_path, capsys):
    fern = shared_data / "nerf_llff_data" / "fern"
    cache = tmp_path / "c"
    out = tmp_path / "o"
    args = ["select", str(fern), "-k", "3", "--cache", str(cache), "--out", str(out)]
    assert main([*args, "--export", "colmap"]) == 1
    err = capsys.readouterr().err
    assert err.strip() == f"conmax3d: error: {REFUSED}"
    assert _cache_entries(cache) == set() and not out.exists()
