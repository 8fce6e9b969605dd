"""deploy/: the sample settings load, the systemd unit verifies, and the TLS + access control
zenoh config works as documented (mutual TLS; viewers read scanseg/**, others get nothing)."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from service import config
from service.publisher import ConfigStore, SensorPublisher

from .conftest import Collector, free_port, wait_matching

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def test_sample_config_loads():
    s = config.resolve(argparse.Namespace(config=str(DEPLOY / "scanseg.toml")))
    (front,) = s.sensors
    assert front.name == "front" and front.url.startswith("tcp://") and front.prefix
    assert s.zenoh.listen == ("tcp/127.0.0.1:7447",) and not s.allow_config_writes
    assert s.zenoh.extra == {"transport/link/tx/lease": 1000}


def unit_entries() -> dict[str, list[str]]:
    entries: dict[str, list[str]] = {}
    for line in (DEPLOY / "scanseg.service").read_text().splitlines():
        if "=" in line and not line.lstrip().startswith(("#", "[")):
            key, _, value = line.partition("=")
            entries.setdefault(key.strip(), []).append(value.strip())
    return entries


def test_systemd_unit_has_the_documented_settings():
    e = unit_entries()
    assert e["Type"] == ["simple"] and e["Restart"] == ["on-failure"]
    assert e["DynamicUser"] == ["yes"] and e["NoNewPrivileges"] == ["yes"]
    assert e["ProtectSystem"] == ["strict"]
    assert "scanseg serve --config /etc/scanseg/scanseg.toml" in e["ExecStart"][0]


def test_systemd_unit_lets_numba_run_and_keeps_its_cache():
    e = unit_entries()
    # numba makes compiled code executable at run time (see the next test)
    assert e.get("MemoryDenyWriteExecute", ["no"]) == ["no"]
    # the install is read-only and /tmp private: the kernels' cache needs a directory that lasts
    assert e["CacheDirectory"] == ["scanseg"]
    assert "NUMBA_CACHE_DIR=/var/cache/scanseg" in e["Environment"]


#: the kernel's form of systemd's MemoryDenyWriteExecute= (Linux >= 6.3): no mapping may become
#: executable after it was writable
_UNDER_MDWE = """
import ctypes, sys
libc = ctypes.CDLL(None, use_errno=True)
if libc.prctl(65, 1, 0, 0, 0) != 0:  # PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN
    sys.exit(77)
import segmenter
"""


def test_numba_cannot_run_under_memory_deny_write_execute():
    """Why the unit has no MemoryDenyWriteExecute=yes: the daemon's first import fails."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_MDWE is Linux's")
    proc = subprocess.run(
        [sys.executable, "-c", _UNDER_MDWE], capture_output=True, text=True, timeout=120
    )
    if proc.returncode == 77:
        pytest.skip("this kernel has no PR_SET_MDWE (Linux < 6.3)")
    assert proc.returncode != 0
    assert "cannot allocate executable memory" in proc.stderr


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_unit_verifies(tmp_path):
    scanseg = Path(sys.executable).with_name("scanseg")
    if not scanseg.exists():
        pytest.skip("no scanseg console script next to the interpreter")
    text = (DEPLOY / "scanseg.service").read_text()
    unit = tmp_path / "scanseg.service"
    unit.write_text(text.replace("/opt/scanseg/venv/bin/scanseg", str(scanseg)))
    proc = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr


def make_certs(d: Path) -> None:
    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d, timeout=60)

    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes"]
    run("req", "-x509", *ec, "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=scanseg-test-ca")  # fmt: skip
    for who, cn in (("daemon", "scanseg-daemon"), ("viewer", "scanseg-viewer"), ("other", "x")):
        run("req", *ec, "-keyout", f"{who}-key.pem", "-out", f"{who}.csr", "-subj", f"/CN={cn}")
        (d / f"{who}.ext").write_text(
            "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n"
        )
        run("x509", "-req", "-in", f"{who}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem",
            "-CAcreateserial", "-days", "2", "-out", f"{who}-cert.pem",
            "-extfile", f"{who}.ext")  # fmt: skip


def tls_client(d: Path, who: str, port: int) -> zenoh.Session:
    c = zenoh.Config()
    for key, value in {
        "mode": "peer",
        "listen/endpoints": [],
        "connect/endpoints": [f"tls/localhost:{port}"],
        "scouting/multicast/enabled": False,
        "scouting/delay": 0,
        "transport/link/tls/root_ca_certificate": str(d / "ca.pem"),
        "transport/link/tls/connect_certificate": str(d / f"{who}-cert.pem"),
        "transport/link/tls/connect_private_key": str(d / f"{who}-key.pem"),
        "transport/link/tls/enable_mtls": True,
    }.items():
        c.insert_json5(key, json.dumps(value))
    return zenoh.open(c)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl to make certificates")
def test_tls_and_access_control_config(tmp_path):
    make_certs(tmp_path)
    port = free_port()
    text = (DEPLOY / "zenoh-tls-acl.json5").read_text()
    text = text.replace("/etc/scanseg/tls", str(tmp_path))
    text = text.replace("tls/0.0.0.0:7447", f"tls/127.0.0.1:{port}")
    (tmp_path / "daemon.json5").write_text(text)
    conf = zenoh.Config.from_file(str(tmp_path / "daemon.json5"))
    assert json.loads(conf.get_json("transport/shared_memory/enabled")) is False  # as serve's
    daemon = zenoh.open(conf)
    sessions = [daemon]
    pub = None
    try:
        pub = SensorPublisher(daemon, "scanseg/front", ConfigStore({"name": "front"}))
        viewer, other = tls_client(tmp_path, "viewer", port), tls_client(tmp_path, "other", port)
        sessions += [viewer, other]
        seen = {"viewer": Collector(), "other": Collector()}
        for who, s in (("viewer", viewer), ("other", other)):
            s.declare_subscriber("scanseg/**", zenoh.handlers.Callback(seen[who].on_sample))
        wait_matching(pub._lines)  # the viewer's subscription passed the ACL
        for _ in range(20):
            pub._lines.put(b"\x80")
            if seen["viewer"].wait_for(lambda c: len(c.samples) >= 1, 0.05):
                break
        assert seen["viewer"].samples and seen["viewer"].samples[0][0] == "scanseg/front/lines"
        replies = []
        for _ in range(50):
            replies = [r for r in viewer.get("scanseg/front/config", timeout=2) if r.ok]
            if replies:
                break
        assert replies, "the viewer may query the config"
        alive = [str(r.ok.key_expr) for r in viewer.liveliness().get("scanseg/**", timeout=2)]
        assert alive == ["scanseg/front/alive"]
        # the other certificate is signed by the same CA but has no policy: nothing for it
        assert [r for r in other.get("scanseg/front/config", timeout=1) if r.ok] == []
        assert [r for r in other.liveliness().get("scanseg/**", timeout=1) if r.ok] == []
        assert seen["other"].samples == []
    finally:
        if pub is not None:
            pub.close()
        for s in sessions:
            s.close()
