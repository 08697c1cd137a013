from ._app.cli import entry

entry()
