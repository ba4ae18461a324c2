"""The `taskverify` command line."""
