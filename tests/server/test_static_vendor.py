"""The vendored JavaScript (server/static/vendor) is exactly what its manifest pins."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

VENDOR = Path(__file__).resolve().parents[2] / "server" / "static" / "vendor"


def test_manifest_pins_every_vendored_file() -> None:
    manifest = json.loads((VENDOR / "manifest.json").read_text())
    listed = set()
    for pkg in manifest["packages"]:
        assert pkg["version"].count(".") == 2, pkg["name"]  # an exact version, not a range
        assert pkg["tarball"].startswith("https://registry.npmjs.org/"), pkg["name"]
        names = {Path(f["file"]).name for f in pkg["files"]}
        assert "LICENSE" in names, f"{pkg['name']} is vendored without its licence"
        for f in pkg["files"]:
            data = (VENDOR / f["file"]).read_bytes()
            assert hashlib.sha256(data).hexdigest() == f["sha256"], (
                f"{f['file']} differs from {pkg['name']} {pkg['version']}'s {f['from']}")
            listed.add(f["file"])
    on_disk = {p.relative_to(VENDOR).as_posix() for p in VENDOR.rglob("*") if p.is_file()}
    assert on_disk - {"manifest.json"} == listed, "files in vendor/ that the manifest does not pin"
