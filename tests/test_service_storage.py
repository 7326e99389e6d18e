"""Upload stores: keys are service-generated (no traversal possible), local puts are renames, and the S3 adapter
moves files through the client calls boto3 provides (an in-memory stand-in for the bucket here)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from service.storage import LocalUploadStore, S3UploadStore, check_key

KEY = "0123456789abcdef0123456789abcdef.npz"


@pytest.mark.parametrize("bad", ["../x.npz", "/etc/passwd", "a/b.npz", "0123.npz", KEY + "/..", "x" * 32 + ".exe"])
def test_keys_that_are_not_service_generated_are_refused(bad: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        check_key(bad)
    with pytest.raises(ValueError):
        LocalUploadStore(tmp_path).delete(bad)


def test_local_store_put_materialize_delete(tmp_path: Path) -> None:
    store = LocalUploadStore(tmp_path / "up")
    staged = store.staging_dir / "a.part"
    staged.write_bytes(b"data")
    store.put(staged, KEY)
    assert not staged.exists() and store.exists(KEY)
    with store.materialize(KEY) as p:
        assert p.read_bytes() == b"data"
    store.delete(KEY)
    store.delete(KEY)  # absent: ignored
    with pytest.raises(FileNotFoundError), store.materialize(KEY):
        pass


class Bucket:
    """The four boto3 S3 client calls the adapter uses, over a dict."""

    def __init__(self) -> None:
        self.objects: dict[tuple[str, str], bytes] = {}

    def upload_file(self, filename: str, bucket: str, key: str) -> None:
        self.objects[bucket, key] = Path(filename).read_bytes()

    def download_file(self, bucket: str, key: str, filename: str) -> None:
        Path(filename).write_bytes(self.objects[bucket, key])

    def delete_object(self, Bucket: str, Key: str) -> None:  # noqa: N803
        self.objects.pop((Bucket, Key), None)

    def head_object(self, Bucket: str, Key: str) -> dict:  # noqa: N803
        if (Bucket, Key) not in self.objects:
            raise KeyError(Key)
        return {}


def test_s3_store_round_trip_through_the_client(tmp_path: Path) -> None:
    bucket = Bucket()
    store = S3UploadStore("inputs", prefix="up/", staging_dir=tmp_path, client=bucket)
    staged = store.staging_dir / "a.part"
    staged.write_bytes(b"video")
    store.put(staged, KEY)
    assert bucket.objects == {("inputs", "up/" + KEY): b"video"} and not staged.exists() and store.exists(KEY)
    with store.materialize(KEY) as p:
        assert p.read_bytes() == b"video"
        tmp = p.parent
    assert not tmp.exists()  # the local copy is removed after use
    store.delete(KEY)
    assert not store.exists(KEY)
    shutil.rmtree(store.staging_dir)
