#!/usr/bin/python3
"""A loopback RTSP server for tests and benchmarks: serves an H.264 MP4 file, as it is coded
(no re-encoding), at rtsp://127.0.0.1:PORT/clip, paced at its own frame rate.

    rtsp_server.py CLIP.mp4 PORT [--sessions]

By default the clip is one shared live stream that every client joins where it is. With
--sessions each client gets its own session that plays the file from its start (the N
simulated cameras of `make capacity` are N clients of one server). Uses GStreamer's RTSP
server through python3-gi (Debian: gir1.2-gst-rtsp-server-1.0). Run it with Debian's
/usr/bin/python3. Prints "ready" once listening.
"""
import sys

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstRtspServer", "1.0")
from gi.repository import GLib, Gst, GstRtspServer  # noqa: E402


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) != 2 or any(a not in ("--sessions",) for a in sys.argv[1:] if a.startswith("--")):
        sys.exit("usage: rtsp_server.py CLIP.mp4 PORT [--sessions]")
    clip, port = args
    Gst.init(None)
    server = GstRtspServer.RTSPServer()
    server.set_address("127.0.0.1")
    server.set_service(port)
    # A benchmark's many clients each hold a connection: room for them.
    server.set_backlog(256)
    factory = GstRtspServer.RTSPMediaFactory()
    factory.set_launch(f"( filesrc location={clip} ! qtdemux ! h264parse config-interval=-1 ! rtph264pay name=pay0 pt=96 )")
    factory.set_shared("--sessions" not in sys.argv)
    server.get_mount_points().add_factory("/clip", factory)
    if server.attach(None) == 0:
        sys.exit(f"rtsp_server.py: cannot listen on 127.0.0.1:{port}")
    print("ready", flush=True)
    GLib.MainLoop().run()


if __name__ == "__main__":
    main()
