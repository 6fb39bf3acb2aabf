"""``tools/real_blender.sh mirror``: the Debian mirror comes from apt's own sources, never from the repository.

Each case writes an apt configuration folder of its own (``VOLRAY_APT_ETC``) and reads what the tool
would hand debootstrap.  The last checks that no tracked file names a registry host this machine is
configured with (apt's and pip's own configuration name them, so this file does not either).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlsplit

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "real_blender.sh"


def mirror(etc: Path, **env) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k != "VOLRAY_DEBIAN_MIRROR"}
    return subprocess.run(["bash", str(TOOL), "mirror"], env={**environ, "VOLRAY_APT_ETC": str(etc), **env},
                          capture_output=True, text=True, check=False, timeout=30)


def write(etc: Path, name: str, text: str) -> None:
    path = etc / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def test_a_deb822_source_gives_its_archive_not_security_or_a_comment(tmp_path):
    write(tmp_path, "sources.list.d/debian.sources",
          "Types: deb\n# http://snapshot.example/archive/debian/20250520T000000Z\nURIs: http://mirror.example/debian/\n"
          "Suites: bookworm bookworm-updates\nComponents: main\n\n"
          "Types: deb\nURIs: http://mirror.example/debian-security\nSuites: bookworm-security\nComponents: main\n")
    done = mirror(tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "http://mirror.example/debian"


def test_security_first_is_skipped_and_a_disabled_stanza_is_not_read(tmp_path):
    write(tmp_path, "sources.list.d/a.sources",
          "Types: deb\nURIs: http://security.example/debian-security\nSuites: trixie-security\n\n"
          "Enabled: no\nTypes: deb\nURIs: http://off.example/debian\nSuites: trixie\n\n"
          "Types: deb-src\nURIs: http://src.example/debian\nSuites: trixie\n\n"
          "Types: deb deb-src\nURIs: http://on.example/debian\nSuites: trixie\n")
    assert mirror(tmp_path).stdout.strip() == "http://on.example/debian"


def test_the_one_line_form_with_options_and_sources_list_first(tmp_path):
    write(tmp_path, "sources.list", "# deb http://commented.example/debian bookworm main\n"
                                    "deb-src http://src.example/debian bookworm main\n"
                                    "deb [arch=amd64 signed-by=/k.gpg] http://one.example/debian bookworm main\n")
    write(tmp_path, "sources.list.d/z.sources", "Types: deb\nURIs: http://later.example/debian\nSuites: bookworm\n")
    write(tmp_path, "sources.list.d/y.list.disabled", "deb http://ignored.example/debian bookworm main\n")
    assert mirror(tmp_path).stdout.strip() == "http://one.example/debian"


def test_no_archive_is_one_clear_line_and_the_override_wins(tmp_path):
    write(tmp_path, "sources.list.d/only.sources", "Types: deb\nURIs: http://s.example/debian-security\n"
                                                   "Suites: bookworm-security\n")
    done = mirror(tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert "no Debian archive" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert mirror(tmp_path, VOLRAY_DEBIAN_MIRROR="http://given.example/debian").stdout.strip() == \
        "http://given.example/debian"


def configured_hosts() -> set[str]:
    """The package registries' hosts this machine is set up with, read from its own configuration (so no
    file of the repository, this one included, has to name one): apt's Debian mirror as the tool reads
    it from apt's sources, and pip's indexes (its configured ones, and the default index it ships with
    and the host that index serves files from)."""
    hosts = set()
    environ = {k: v for k, v in os.environ.items() if k not in ("VOLRAY_DEBIAN_MIRROR", "VOLRAY_APT_ETC")}
    done = subprocess.run(["bash", str(TOOL), "mirror"], env=environ, capture_output=True, text=True, check=False,
                          timeout=30)
    if done.returncode == 0:
        hosts.add(urlsplit(done.stdout.strip()).hostname)
    listed = subprocess.run([sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True,
                            check=False, timeout=60)
    for line in listed.stdout.splitlines():
        key, _, value = line.partition("=")
        if key.endswith(("index-url", "extra-index-url")):
            hosts.update(urlsplit(url).hostname for url in value.strip("'\"").split())
    try:
        from pip._internal.models.index import PyPI  # pip's built-in default index
    except ImportError:
        pass
    else:
        hosts.update((PyPI.netloc, PyPI.file_storage_domain))
    return {host for host in hosts if host}


def test_no_file_of_the_repository_names_a_registry_host():
    hosts = configured_hosts()
    assert hosts, "this machine configures no package registry to look for"
    for host in sorted(hosts):
        tracked = subprocess.run(["git", "grep", "-lIF", host, "--", "."], cwd=ROOT, capture_output=True, text=True,
                                 check=False)
        assert tracked.stdout.strip() == "", f"a registry host of this machine is written in {tracked.stdout.split()}"
