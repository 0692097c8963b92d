"""View node declarations: the DanceDJ browser screen as a live sink."""
from __future__ import annotations

from typing import Annotated

from kagura.runner import Param, node, note


@node("view.dance", version=1, output="clients")
class DanceView:
    """Show the live DanceDJ mix in browsers: decks A and B, the mix, timelines, beat bars.

    Serves the seed's performer screen (section 5.5, figs. 5.2 and 5.6) on http://HOST:PORT/
    and the audience (projector) view, the mixed character alone, on /?audience=1. The server
    starts on the first tick and prints both URLs on stderr; every frame is pushed to every
    connected browser as Server-Sent Events. A slow or closed browser skips frames and never
    delays the loop. Output: the number of browsers connected now. See docs/live_view.md.
    """

    def __init__(self, *, host: Annotated[str, Param("interface to serve on; 0.0.0.0 lets other machines connect")] = "127.0.0.1",
                 port: Annotated[int, Param("TCP port; 0 picks a free one", ge=0, le=65535)] = 8765,
                 open_browser: Annotated[bool, Param("open the performer's page in the default browser")] = False):
        self.host, self.port, self.open_browser = host, port, open_browser
        self.server = None

    def tick(self, t: float, events: list, frame: dict) -> int:
        if self.server is None:
            from .server import ViewServer

            self.server = ViewServer(self.host, self.port)
            url = self.server.start()
            note(f"performer screen {url}  audience {self.server.audience_url}")
            if self.open_browser:
                import webbrowser

                webbrowser.open(url)
        self.server.publish(frame)
        return self.server.clients

    def close(self):
        if self.server is None:
            return None
        s = self.server.stats()
        self.server.close()
        note(f"{s['published']} frames published, {s['closed']['count']} browser stream(s), "
             f"{s['dropped']} frames skipped by slow browsers")
        return 0
