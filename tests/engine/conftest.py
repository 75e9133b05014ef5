import pytest

from fabflow.engine.registry import Registry


@pytest.fixture(scope="session")
def reg() -> Registry:
    r = Registry()
    r.add_module("tests.engine.testnodes")
    return r
