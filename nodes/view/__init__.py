"""Browser views of a live performance (seed section 5.5, figures 5.2 and 5.6).

:mod:`server` is a small stdlib HTTP server on 127.0.0.1 that serves the DanceDJ screen
(``static/``) and pushes each frame of the live loop to every connected browser as
Server-Sent Events. Node declarations live in :mod:`nodes`.
"""
