import sys

try:
    from shimmerlive.cli import main
except KeyboardInterrupt:  # Ctrl-C in the first moments: a line, not a traceback
    sys.stderr.write("shimmerlive: interrupted\n")
    raise SystemExit(130) from None

raise SystemExit(main())
