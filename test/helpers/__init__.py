"""Shared pieces of the tests (no tests here).

``helpers.nodes``: node processes, the wire and the test-side IDL types;
``helpers.faults``: fault-injection relays and observers; ``helpers.fuzz``: hypothesis
settings. test/conftest.py's directory is on sys.path, so every test, in test/ or in
test/integration/, imports them as ``helpers.<name>``.
"""
