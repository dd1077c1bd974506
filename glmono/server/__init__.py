"""``glmono serve``: a local web app (FastAPI + a single-page front end) on the engine.

:mod:`.project` keeps a project folder of plain files, :mod:`.tiles` serves image
pyramids, :mod:`.app` is the HTTP API, ``static/`` the page. The server binds to
127.0.0.1 only (:func:`.serve.make_server`).
"""
