"""The command line: the app and its error handling (app), one module per command."""
