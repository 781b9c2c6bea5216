#!/usr/bin/env python3
"""Make a test CA and one certificate per swarm process (the secure profile, issue 6).

    python deploy/secure/make_certs.py --out certs --robots 1-5 --router-host 192.0.2.10

writes certs/ca.pem, certs/ca-key.pem and certs/<name>.pem + certs/<name>-key.pem for
router, world, robot-1..robot-5, monitor, launcher. Uses the `cryptography` package
(pip install 'swarm-formation[secure]') when installed, else the openssl command
(--backend openssl forces it). Run again with more --robots to add identities with the same CA.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # works from a plain checkout

from launcher.secure import main

if __name__ == "__main__":
    sys.exit(main(["certs", *sys.argv[1:]]))
