"""Run inside a network namespace: wait until n agents finished, write their estimates to a JSON file."""

from __future__ import annotations

import json
import sys

from ros_listen import Listener


def main() -> int:
    n, ns, out, timeout = int(sys.argv[1]), sys.argv[2], sys.argv[3], float(sys.argv[4])
    listener = Listener(n, ns, name="collector")
    ok = listener.spin_until(
        lambda: len(listener.status) == n and all(s.get("finished") == "True" for s in listener.status.values()),
        timeout,
    )
    listener.spin_for(1.0)
    data = {"finished": ok, "status": {str(i): s for i, s in listener.status.items()},
            "estimates": {str(i): [e[0].tolist(), e[1].tolist()] for i, e in listener.estimates.items()}}
    with open(out, "w") as fh:
        json.dump(data, fh)
    listener.close()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
