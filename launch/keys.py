"""`python -m launch.keys NAME [--dir keys]`: this machine's CURVE key pair, for graphs across hosts.

Writes `DIR/NAME.key` (the public key: copy it into the keys folder of every other machine of the
graph) and `DIR/NAME.key_secret` (stays here, readable by this user only). A machine lets in only the
machines whose `.key` files its folder holds. Refuses to overwrite a pair (a new one would lock this
machine out of every graph that lists the old one): one line, exit status 2.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

import zmq.auth


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launch.keys", description=__doc__.split("\n\n")[0])
    parser.add_argument("name", help="this machine's name, as the launch file's machines: map calls it")
    parser.add_argument("--dir", type=Path, default=Path("keys"), help="the keys folder (default ./keys)")
    ns = parser.parse_args(argv)
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", ns.name):
        print(f"error: machine name {ns.name!r}: use letters, digits, _ and - (as in the launch file)", file=sys.stderr)
        return 2
    secret = ns.dir / f"{ns.name}.key_secret"
    if secret.exists() or (ns.dir / f"{ns.name}.key").exists():
        print(f"error: {ns.dir / ns.name}.key already exists; keep it (machines list it) or delete both "
              f"{ns.name}.key and {ns.name}.key_secret first", file=sys.stderr)
        return 2
    try:
        ns.dir.mkdir(parents=True, exist_ok=True)
        old = os.umask(0o077)
        try:
            public_file, secret_file = zmq.auth.create_certificates(ns.dir, ns.name)
        finally:
            os.umask(old)
        os.chmod(secret_file, 0o600)
        os.chmod(public_file, 0o644)  # public: to be copied
    except OSError as exc:
        print(f"error: {ns.dir}: cannot write the keys ({exc.strerror}); pass --dir a folder you can write",
              file=sys.stderr)
        return 2
    print(f"wrote {public_file} (copy it to the keys folder of every other machine of the graph)")
    print(f"wrote {secret_file} (stays on this machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
