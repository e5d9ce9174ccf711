"""A throwaway PostgreSQL server on loopback, for one machine: ``initdb`` + ``pg_ctl`` in a directory.

The second deployment shape of docs/scaling.md and the PostgreSQL test start one with
``python -m assets.local_postgres start DIR --port P`` (it prints the URL for
``python -m assets.instance PATH --postgres URL``) and stop it with ``... stop DIR``. It listens on
127.0.0.1 only and trusts every local connection: a scratch database, not a production one.

The server binaries come from the Debian package ``postgresql`` (``make test`` installs it when
missing). ``initdb`` refuses to run as root, so as root the server runs as the package's system
user ``postgres`` (``runuser``).
"""
from __future__ import annotations

import argparse
import glob
import os
import pwd
import shutil
import subprocess
import sys
from pathlib import Path

BINARIES = ("initdb", "pg_ctl", "createdb")
DEBIAN_BIN_GLOB = "/usr/lib/postgresql/*/bin"  # Debian keeps server binaries off PATH, one folder per major version
SERVER_USER = "postgres"  # the system user the Debian package creates; runs the server when we are root
DB_USER = "dagster"
DB_NAME = "dagster"
HOST = "127.0.0.1"
START_TIMEOUT_S = 60
INSTALL_HINT = "install the Debian package postgresql (apt-get install -y postgresql; `make test` does it when missing)"


def find_binaries() -> dict[str, Path]:
    """initdb, pg_ctl and createdb of one version: the newest /usr/lib/postgresql/<ver>/bin, else each on PATH."""
    def version(d: Path) -> int:
        return int(d.parent.name) if d.parent.name.isdigit() else -1

    dirs = sorted((Path(d) for d in glob.glob(DEBIAN_BIN_GLOB) if all((Path(d) / b).exists() for b in BINARIES)),
                  key=version)
    if dirs:
        return {b: dirs[-1] / b for b in BINARIES}
    on_path = {b: shutil.which(b) for b in BINARIES}
    if all(on_path.values()):
        return {b: Path(p).resolve() for b, p in on_path.items()}
    raise FileNotFoundError(f"PostgreSQL server binaries {', '.join(BINARIES)}: expected under {DEBIAN_BIN_GLOB} "
                            f"or on PATH; {INSTALL_HINT}")


def _as_server_user(cmd: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return cmd
    try:
        pwd.getpwnam(SERVER_USER)
    except KeyError:
        raise RuntimeError(f"running as root: expected a system user {SERVER_USER!r} to run the server as "
                           f"(initdb refuses root); {INSTALL_HINT}") from None
    return ["runuser", "-u", SERVER_USER, "--", *cmd]


def _run(cmd: list[str]) -> None:
    r = subprocess.run(_as_server_user(cmd), capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{Path(cmd[0]).name} failed ({r.returncode}): {(r.stderr or r.stdout).strip()[-800:]}")


def url(port: int) -> str:
    return f"postgresql://{DB_USER}@{HOST}:{port}/{DB_NAME}"


def start(data_dir: str | Path, port: int) -> str:
    """Create a cluster in the empty or missing ``data_dir``, start it on 127.0.0.1:``port``, return its URL."""
    data_dir = Path(data_dir).absolute()
    if data_dir.exists() and any(data_dir.iterdir()):
        raise FileExistsError(f"postgres data directory {data_dir}: expected a missing or empty directory")
    bins = find_binaries()
    data_dir.mkdir(parents=True, exist_ok=True)
    data_dir.chmod(0o700)
    if os.geteuid() == 0:
        user = pwd.getpwnam(SERVER_USER)
        os.chown(data_dir, user.pw_uid, user.pw_gid)
        if subprocess.run(_as_server_user(["test", "-w", str(data_dir)])).returncode != 0:
            raise PermissionError(f"postgres data directory {data_dir}: expected its parents to be enterable by "
                                  f"user {SERVER_USER} (chmod o+x each of them)")
    _run([str(bins["initdb"]), "-D", str(data_dir), "-U", DB_USER, "--auth=trust", "-E", "UTF8", "--no-sync"])
    # sockets in the data directory: no write access to /var/run/postgresql is needed
    _run([str(bins["pg_ctl"]), "-D", str(data_dir), "-l", str(data_dir / "server.log"), "-w",
          "-t", str(START_TIMEOUT_S), "-o", f"-h {HOST} -p {port} -k {data_dir}", "start"])
    _run([str(bins["createdb"]), "-h", HOST, "-p", str(port), "-U", DB_USER, DB_NAME])
    return url(port)


def stop(data_dir: str | Path) -> None:
    """Stop the server of ``data_dir`` (fast shutdown: open connections are closed)."""
    _run([str(find_binaries()["pg_ctl"]), "-D", str(Path(data_dir).absolute()), "-m", "fast", "-w", "stop"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="action", required=True)
    s = sub.add_parser("start", help="create and start a server; prints its URL")
    s.add_argument("data_dir")
    s.add_argument("--port", type=int, default=5432)
    sub.add_parser("stop", help="stop the server of DATA_DIR").add_argument("data_dir")
    args = ap.parse_args(argv)
    try:
        if args.action == "start":
            print(start(args.data_dir, args.port))
        else:
            stop(args.data_dir)
    except (OSError, RuntimeError) as exc:
        raise SystemExit(str(exc)) from None
    return 0


if __name__ == "__main__":
    sys.exit(main())
