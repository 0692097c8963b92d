from kagura.runner.cli import main

raise SystemExit(main())
