"""The front page at /: the version, the links a newcomer needs, no study data, no cookie."""

from __future__ import annotations

import re

from app.resources import version


def test_the_front_page_links_the_login_the_api_docs_and_the_health_check(client, manager):
    manager.create_session(algorithm="jpal-ha", seed=3)
    reply = client.get("/")
    assert reply.status_code == 200
    assert reply.headers["content-type"].startswith("text/html")
    links = set(re.findall(r'href="([^"]+)"', reply.text))
    assert {"/login", "/docs", "/health"} <= links
    assert version() in reply.text
    assert "/s/" not in reply.text and "set-cookie" not in reply.headers
    for target in ("/login", "/docs", "/health"):
        assert client.get(target).status_code == 200
