"""Upload stores: keys are service-generated (no traversal possible), local puts are renames, and the S3 adapter
moves files through the client calls boto3 provides (an in-memory stand-in for the bucket here)."""

from __future__ import annotations

import datetime as dt
import os
import shutil
import time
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
    """The boto3 S3 client calls the adapter uses, over a dict."""

    def __init__(self) -> None:
        self.objects: dict[tuple[str, str], bytes] = {}
        self.modified: dict[tuple[str, str], dt.datetime] = {}

    def upload_file(self, filename: str, bucket: str, key: str) -> None:
        self.objects[bucket, key] = Path(filename).read_bytes()
        self.modified[bucket, key] = dt.datetime.now(dt.UTC)

    def get_paginator(self, name: str) -> Bucket:
        assert name == "list_objects_v2"
        return self

    def paginate(self, Bucket: str, Prefix: str) -> list[dict]:  # noqa: N803  (one page per object)
        return [{"Contents": [{"Key": k, "LastModified": self.modified[b, k]}]}
                for b, k in sorted(self.objects) if b == Bucket and k.startswith(Prefix)]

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


@pytest.mark.parametrize("backend", ["local", "s3"])
def test_stores_list_the_keys_older_than_an_age(backend: str, tmp_path: Path) -> None:
    """What the reaper's orphan sweep reads: only service keys, only old ones."""
    bucket = Bucket()
    store = LocalUploadStore(tmp_path / "u") if backend == "local" else S3UploadStore(
        "inputs", prefix="up/", staging_dir=tmp_path, client=bucket)
    keys = ["a" * 32 + ".npz", "b" * 32 + ".video", "c" * 32 + ".npz"]
    for key in keys:
        staged = store.staging_dir / "a.part"
        staged.write_bytes(b"x")
        store.put(staged, key)
    now = time.time()
    if backend == "local":
        (store.root / "README").write_text("not a key")
        for key in keys[:2]:
            os.utime(store.root / key, (now - 100, now - 100))
    else:
        bucket.objects["inputs", "up/README"] = b"not a key"
        for key in keys[:2]:
            bucket.modified["inputs", "up/" + key] = dt.datetime.fromtimestamp(now - 100, dt.UTC)
        bucket.modified["inputs", "up/README"] = dt.datetime.fromtimestamp(now - 100, dt.UTC)
    assert sorted(store.keys_older_than(50, now)) == keys[:2]
    assert sorted(store.keys_older_than(0, now + 1)) == keys
