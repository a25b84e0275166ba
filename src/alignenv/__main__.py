from alignenv.cli import main

raise SystemExit(main())
