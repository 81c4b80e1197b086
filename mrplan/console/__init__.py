"""The operator's console: a live mission in a browser, over an HTTP API (``mrplan console``).

``model`` holds what the console knows of one mission (no network: fed message by message,
unit-tested), ``views`` turns it into what the page shows (the Gantt, the map, the team),
``feed`` subscribes to the mission's key space and feeds the model, ``control`` signs and
sends an operator's changes as ``mrplan amend`` does, ``api`` is the HTTP API (FastAPI) and
``server`` the command. The page (``static/``) ships in the package: no build step, no
network at run time. Everything here imports FastAPI only in ``api`` and ``server``, so
``mrplan`` works without the ``console`` extra.
"""
