"""Controllers: gains and designs, surfaces and laws, observers (see the modules)."""
