from shimmerlive.cli import main

raise SystemExit(main())
