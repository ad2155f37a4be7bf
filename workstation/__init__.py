"""The examiner's workstation: `digibot app CASE_DIR`, a local web app over one case folder (docs in README).

`session.py` holds the case being edited (landmarks, revision, edit log, undo/redo, the live fit),
`suggest.py` the suggested landmarks, `guard.py` what a request may touch, `server.py` the HTTP routes,
`static/` the page (three.js vendored under `static/vendor/`).
"""
