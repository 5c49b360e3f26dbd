#!/usr/bin/python3
"""A loopback RTSP server for tests: serves an H.264 MP4 file at rtsp://127.0.0.1:PORT/clip.

    rtsp_server.py CLIP.mp4 PORT

Uses GStreamer's RTSP server through python3-gi (Debian: gir1.2-gst-rtsp-server-1.0). Run it
with Debian's /usr/bin/python3. Prints "ready" once listening.
"""
import sys

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstRtspServer", "1.0")
from gi.repository import GLib, Gst, GstRtspServer  # noqa: E402


def main():
    clip, port = sys.argv[1], sys.argv[2]
    Gst.init(None)
    server = GstRtspServer.RTSPServer()
    server.set_address("127.0.0.1")
    server.set_service(port)
    factory = GstRtspServer.RTSPMediaFactory()
    factory.set_launch(f"( filesrc location={clip} ! qtdemux ! h264parse ! rtph264pay name=pay0 pt=96 )")
    factory.set_shared(True)
    server.get_mount_points().add_factory("/clip", factory)
    server.attach(None)
    print("ready", flush=True)
    GLib.MainLoop().run()


if __name__ == "__main__":
    main()
