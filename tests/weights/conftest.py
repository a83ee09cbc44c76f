"""Fixtures of the weights tests: no connection leaves the loopback interface, and each test gets a
private Hugging Face home and monsterpp state."""

from __future__ import annotations

import socket
import time

import pytest

from monsterpp import cli
from monsterpp.weights import hub


@pytest.fixture(autouse=True)
def no_internet(monkeypatch):
    """Fail loudly if anything tries to connect anywhere but the loopback interface."""
    real_connect = socket.socket.connect

    def connect(self, address):
        if self.family in (socket.AF_INET, socket.AF_INET6) and address[0] not in ("127.0.0.1", "::1"):
            raise AssertionError(f"a test tried to reach {address}")
        return real_connect(self, address)

    monkeypatch.setattr(socket.socket, "connect", connect)


@pytest.fixture
def env(tmp_path, monkeypatch):
    """A private Hugging Face home and monsterpp state, online, no proxies."""
    import huggingface_hub.constants

    for var in ("HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE", "HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE", hub.STATE_ENV,
                hub.DEFAULT_WEIGHTS_ENV, cli.WEIGHTS_ENV, "HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY",
                "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    monkeypatch.setenv("HF_HUB_DISABLE_TELEMETRY", "1")
    # huggingface_hub reads HF_HUB_OFFLINE once, at import; these tests decide it themselves.
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", False)
    # Read chunks of 64 KiB instead of 10 MB, so that a 1 MiB transfer cut half-way has delivered data to
    # resume from (with 10 MB chunks nothing would reach the file before the cut, and it would restart).
    monkeypatch.setattr(huggingface_hub.constants, "DOWNLOAD_CHUNK_SIZE", 64 * 1024)
    # huggingface_hub sleeps between retries (1 s and up); the tests need the retries, not the waiting.
    import huggingface_hub.file_download as fd
    import huggingface_hub.utils._http as http
    fast = type("fast_time", (), {"sleep": staticmethod(lambda s: None), "time": staticmethod(time.time),
                                  "monotonic": staticmethod(time.monotonic), "perf_counter": staticmethod(time.perf_counter)})
    monkeypatch.setattr(fd, "time", fast)
    monkeypatch.setattr(http, "time", fast)
    return tmp_path
