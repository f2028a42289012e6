"""`python -m xquad_hil.perf peer URL | pong`: the peers `perf` starts in their own process."""
import sys

from .peers import peer, pong


def main(argv: list[str]) -> int:
    if argv[:1] == ["peer"]:
        peer(argv[1])
        return 0
    if argv[:1] == ["pong"]:
        pong(sys.stdout)
        return 0
    print("usage: python -m xquad_hil.perf peer URL | pong (helpers of `xquad-hil perf`)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
