from graspstate.cli import main

raise SystemExit(main())
