"""The view server answers only requests that name it (DNS rebinding) and sends no CORS
headers unless asked."""
import http.client
import json

import pytest

from kagura.nodes.view.server import ViewServer

pytestmark = pytest.mark.timeout(60)


def _get(view, path="/state.json", host=None):
    c = http.client.HTTPConnection("127.0.0.1", view.port, timeout=5)
    c.putrequest("GET", path, skip_host=True)
    if host is not None:
        c.putheader("Host", host)
    c.endheaders()
    r = c.getresponse()
    body = r.read()
    c.close()
    return r.status, dict(r.getheaders()), body


@pytest.fixture
def view():
    with ViewServer(port=0) as v:
        yield v


@pytest.mark.parametrize("host", ["evil.example:{port}", "evil.example", "127.0.0.1.nip.io:{port}",
                                  "localhost.evil.example:{port}", "127.0.0.1:{other}", "localhost:{other}",
                                  None, "[not-an-ip", "127.0.0.1:notaport"])
@pytest.mark.parametrize("path", ["/state.json", "/ws", "/"])
def test_a_request_that_does_not_name_this_server_is_refused(view, host, path):
    host = host and host.format(port=view.port, other=view.port + 1 if view.port < 65535 else 1)
    status, headers, body = _get(view, path, host)
    assert status == 421, (host, status)
    assert b"{" not in body and b"<html" not in body.lower()      # neither the state nor the page


@pytest.mark.parametrize("host", ["127.0.0.1:{port}", "localhost:{port}", "LOCALHOST:{port}", "127.0.0.1",
                                  "[::1]:{port}"])
def test_the_names_this_server_serves_are_answered(view, host):
    status, headers, body = _get(view, "/state.json", host.format(port=view.port))
    assert status == 200 and isinstance(json.loads(body), dict)


def test_no_cors_header_unless_asked(view):
    status, headers, _ = _get(view, "/state.json", f"127.0.0.1:{view.port}")
    assert status == 200 and not any(k.lower().startswith("access-control") for k in headers)


def test_cors_origin_and_allowed_hosts_are_explicit_opt_ins():
    with ViewServer(port=0, cors_origin="http://stage.local:8080", allowed_hosts=["stage.local"]) as v:
        status, headers, _ = _get(v, "/state.json", f"stage.local:{v.port}")
        assert status == 200 and headers["Access-Control-Allow-Origin"] == "http://stage.local:8080"
        assert _get(v, "/state.json", f"other.local:{v.port}")[0] == 421
