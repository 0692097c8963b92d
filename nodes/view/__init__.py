"""Browser views of a live performance (seed section 5.5, figures 5.2 and 5.6).

:mod:`server` serves the DanceDJ screen (``static/``) on 127.0.0.1 over HTTP and pushes each
frame of the live loop to every connected browser over a WebSocket (the ``websockets``
package), which also carries the performer page's microphone up (:mod:`mic`); :mod:`face`
encodes the face the pages draw. Node declarations live in :mod:`nodes`.
"""
