"""``python -m mock_device``: see mock_device.cli."""

from mock_device.cli import main

raise SystemExit(main())
