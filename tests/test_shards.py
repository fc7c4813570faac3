"""``--shard I/N`` and ``eqscan merge`` (issue 12): the shares of a run assembled give the
single-process file dataset by dataset; a missing, duplicated or incomplete share is
named and refused (exit status 2)."""

import shutil

import pytest

from eqscan import cli
from eqscan.io.executor import Share
from eqscan.shards import ShareError, merge_shares, run_share
from _distributed import assert_same_file

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory, tiny_study):
    """The single-process file and the three shares of the same study."""
    d = tmp_path_factory.mktemp("shards")
    config, one = tiny_study
    shares = [run_share(config, d / "sharded.h5", Share(i, 3), quiet=True) for i in range(3)]
    return d, one, shares


def test_share_units_partition_the_run():
    owned = [Share(i, 3).owns(5, 7) for i in range(3)]
    assert sorted(sum(owned, [])) == list(range(7))
    assert owned[0] == [1, 4]                  # run-wide numbers 6 and 9: ≡ 0 (mod 3)
    with pytest.raises(ValueError, match="--shard 3/3"):
        Share(3, 3)
    with pytest.raises(ValueError, match="expected I/N"):
        Share.parse("1of3")


def test_merged_shares_are_the_single_process_file(runs):
    d, one, shares = runs
    assert [p.name for p in shares] == [f"sharded.h5.shard-{i}-of-3" for i in range(3)]
    merged = merge_shares(reversed(shares), d / "sharded.h5", quiet=True)
    assert_same_file(one, merged)
    assert not (d / "sharded.h5.partial").exists()           # the checkpoint is removed


def test_missing_duplicated_and_incomplete_shares_are_named(runs, tmp_path, capsys):
    d, _, shares = runs
    out = tmp_path / "m.h5"
    with pytest.raises(ShareError, match=r"missing share\(s\) of 3: 1/3 \(.*sharded.h5.shard-1-of-3\)"):
        merge_shares([shares[0], shares[2]], out, quiet=True)
    copy = tmp_path / "copy-of-share-2"
    shutil.copytree(shares[2], copy)
    with pytest.raises(ShareError, match="share 2/3 given 2 times: .*shard-2-of-3, .*copy-of-share-2"):
        merge_shares([*shares, copy], out, quiet=True)
    next(p for p in (copy / "scan0000").glob("chunk_*.h5")).unlink()
    with pytest.raises(ShareError, match=r"share 2/3 \(.*copy-of-share-2\): stage scan0000 chunk \d+ "
                                         r"is missing or damaged; rerun it with --shard 2/3 --resume"):
        merge_shares([shares[0], shares[1], copy], out, quiet=True)
    assert cli.main(["merge", str(shares[0]), "-o", str(out), "--no-figures", "-q"]) == 2
    assert "missing share(s) of 3: 1/3" in capsys.readouterr().err
    assert not out.exists()
