"""meshcat plumbing for :mod:`flexpin.viz`: a loopback meshcat server, and an offline recorder
that writes meshcat's static HTML without any server.

* :class:`LiveServer` runs meshcat's own ``ZMQWebSocketBridge`` in a child process, bound to
  127.0.0.1 only (meshcat 0.3.2 binds its web server to every interface), starting at a requested
  port and moving to the next free one when it is taken.  Run directly as
  ``python -m flexpin.viz.meshcat_server --port P`` it is that child.
* :class:`RecordingWindow` stands in for meshcat's ``ViewerWindow``: a ``meshcat.Visualizer``
  built on it records commands into meshcat's own ``SceneTree``, and ``Visualizer.static_html()``
  returns one self-contained page (viewer JavaScript inlined, every command embedded).
"""

from __future__ import annotations

import argparse
import atexit
import base64
import contextlib
import html
import io
import os
import signal
import subprocess
import sys
import tempfile
import threading

from ..errors import InputError

#: First port tried for the web page when none is given (meshcat's own default).
DEFAULT_PORT = 7000
#: How many consecutive ports are tried before giving up.
PORT_TRIES = 100


def import_meshcat():
    """``import meshcat``, quieting the pyzmq deprecation warning meshcat 0.3.2 triggers."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="zmq.eventloop.ioloop is deprecated", category=DeprecationWarning)
        import meshcat
        import meshcat.servers.zmqserver  # noqa: F401  (the module that imports it)
    return meshcat


# ====================================================================== offline recorder
class RecordingWindow:
    """A meshcat ``ViewerWindow`` look-alike that keeps the scene in memory.

    Commands are stored exactly as meshcat's server stores them (msgpack blobs in a
    ``SceneTree``), so :meth:`get_scene` writes the same scene the live server would send.

    Parameters
    ----------
    title : str
        ``<title>`` of the page.
    caption : str
        A line of text shown over the top-left corner of the page (empty for none).
    float_precision : {"single", "double"}
        How floats are packed; "single" halves the size of animation tracks.
    overlay_html : str
        HTML shown over the bottom-left corner of the page (e.g. a colour legend); empty for none.
    """

    def __init__(
        self, title: str = "flexpin", caption: str = "", float_precision: str = "single", overlay_html: str = ""
    ):
        import_meshcat()
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.title = title
        self.caption = caption
        self.float_precision = float_precision
        self.overlay_html = overlay_html
        self.web_url = None

    def send(self, command) -> None:
        """Record one meshcat command (``SetObject``, ``SetTransform``, ``SetAnimation`` …)."""
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        blob = umsgpack.packb(data, force_float_precision=self.float_precision)
        path = [p for p in data["path"].split("/") if p]
        node = find_node(self.tree, path)
        kind = data["type"]
        if kind == "set_object":
            node.object = blob
            node.properties = []
        elif kind == "set_transform":
            node.transform = blob
        elif kind == "set_property":
            node.properties.append(blob)
        elif kind == "set_animation":
            node.animation = blob
        elif kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree.clear()
        else:  # pragma: no cover - meshcat has no other scene commands
            raise ValueError(f"unsupported meshcat command {kind!r}")

    def commands(self) -> list[str]:
        """The recorded scene as base64 msgpack commands, in the order a viewer must apply them
        (objects, properties and transforms first, animations last)."""
        from meshcat.servers.tree import walk

        blobs, animations = [], []
        for node in walk(self.tree):
            if node.object is not None:
                blobs.append(node.object)
            blobs.extend(node.properties)
            if node.transform is not None:
                blobs.append(node.transform)
            if node.animation is not None:
                animations.append(node.animation)
        return [base64.b64encode(b).decode("ascii") for b in blobs + animations]

    def get_scene(self) -> str:
        """The whole scene as one HTML page that needs no server and no network.

        Commands are decoded synchronously in recording order (objects and transforms first,
        animations last), and ``window.viewer`` is the ``MeshCat.Viewer``.
        """
        commands = ",\n".join('"' + c + '"' for c in self.commands())
        caption = f'<div id="flexpin-caption">{html.escape(self.caption)}</div>' if self.caption else ""
        if self.overlay_html:
            caption += f'<div id="flexpin-overlay">{self.overlay_html}</div>'
        return _PAGE.format(title=html.escape(self.title), mainminjs=viewer_js(), commands=commands, caption=caption)

    def connect_zmq(self):  # the Visualizer API never needs these offline
        pass

    def close(self):
        pass


def viewer_js() -> str:
    """meshcat's viewer bundle (``main.min.js``, ~0.85 MB), safe to put inside a ``<script>``."""
    path = os.path.join(os.path.dirname(import_meshcat().__file__), "viewer", "dist", "main.min.js")
    with open(path, encoding="utf-8") as f:
        return f.read().replace("</script", "<\\/script")


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#flexpin-caption {{ position: absolute; left: 8px; top: 6px; font: 14px sans-serif; color: #fff;
  text-shadow: 0 0 3px #000; pointer-events: none; }}
#flexpin-overlay {{ position: absolute; left: 8px; bottom: 8px; background: rgba(255,255,255,0.85);
  border-radius: 4px; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
{caption}
<script>
{mainminjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var commands = [
{commands}
  ];
  for (var i = 0; i < commands.length; i++) {{
    var s = atob(commands[i]);
    var bytes = new Uint8Array(s.length);
    for (var j = 0; j < s.length; j++) bytes[j] = s.charCodeAt(j);
    viewer.handle_command_bytearray(bytes);
  }}
  window.flexpin_loaded = true;
}})();
</script>
</body>
</html>
"""


# ====================================================================== live server
class LiveServer:
    """A meshcat server on loopback in a child process, and a ``meshcat.Visualizer`` on it.

    Parameters
    ----------
    port : int, optional
        First port tried for the web page (default 7000); the next free one is taken when it is
        in use, up to ``PORT_TRIES`` ports on.
    timeout : float
        Seconds to wait for the server to start.

    Attributes
    ----------
    url : str
        The page to open (``http://127.0.0.1:PORT/static/``).
    port : int
        The web port actually used; ``requested_port`` is the one asked for.
    visualizer : meshcat.Visualizer
    """

    def __init__(self, port: int | None = None, timeout: float = 30.0):
        requested = DEFAULT_PORT if port is None else _port(port)
        self.requested_port = requested
        self._stderr = tempfile.TemporaryFile()
        cmd = [
            sys.executable,
            "-u",
            "-m",
            "flexpin.viz.meshcat_server",
            "--port",
            str(requested),
            "--tries",
            str(int(PORT_TRIES)),
        ]
        self.process = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=self._stderr, stdin=subprocess.DEVNULL, start_new_session=True
        )
        atexit.register(self.close)
        try:
            info = self._read_startup(timeout)
        except BaseException:
            self.close()
            raise
        self.zmq_url, self.url, self.port = info["zmq_url"], info["web_url"], int(info["port"])
        threading.Thread(target=self._drain, daemon=True).start()
        meshcat = import_meshcat()

        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
            self.visualizer = meshcat.Visualizer(zmq_url=self.zmq_url)

    def _read_startup(self, timeout: float) -> dict:
        info = {}
        lines = []

        def reader():
            _block_stop_signals()
            for raw in self.process.stdout:
                line = raw.decode("utf-8", "replace").strip()
                lines.append(line)
                if line.startswith("ready"):
                    return

        th = threading.Thread(target=reader, daemon=True)
        th.start()
        th.join(timeout)
        for line in lines:
            if "=" in line:
                k, v = line.split("=", 1)
                info[k] = v
        if th.is_alive() or not {"zmq_url", "web_url", "port"} <= set(info):
            self._stderr.seek(0)
            err = self._stderr.read().decode("utf-8", "replace").strip().splitlines()
            why = err[-1] if err else ("timed out" if th.is_alive() else "exited")
            if "no free port" in why:
                raise InputError(f"port: {why}")
            raise RuntimeError(f"the meshcat server did not start ({why})")
        return info

    def _drain(self):
        _block_stop_signals()
        with contextlib.suppress(Exception):
            for _ in self.process.stdout:
                pass

    @property
    def moved(self) -> bool:
        """True when the requested port was busy and another one was taken."""
        return self.port != self.requested_port

    def wait_for_client(self) -> None:
        """Block until a browser has opened the page."""
        self.visualizer.wait()

    def close(self) -> None:
        """Stop the server (idempotent).  The visualizer's zmq socket is closed first, without
        linger: an open socket of meshcat's class-wide zmq context can hold the interpreter's exit
        once its server is gone."""
        vis = getattr(self, "visualizer", None)
        sock = getattr(getattr(vis, "window", None), "zmq_socket", None)
        if sock is not None:
            with contextlib.suppress(Exception):
                sock.close(linger=0)
        proc = getattr(self, "process", None)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        with contextlib.suppress(Exception):
            self._stderr.close()


def _block_stop_signals() -> None:
    """Block SIGINT and SIGTERM in the calling (helper) thread, so that the OS delivers them to the
    main thread, where Python raises KeyboardInterrupt (POSIX; a no-op elsewhere)."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})


def _port(port) -> int:
    if isinstance(port, bool) or not isinstance(port, (int,)) and not (isinstance(port, str) and port.isdigit()):
        raise InputError(f"port: must be an integer in 1024 … 65535, got {port!r}")
    p = int(port)
    if not 1024 <= p <= 65535:
        raise InputError(f"port: must be an integer in 1024 … 65535, got {port!r}")
    return p


def _serve(port: int, tries: int = PORT_TRIES) -> None:
    """Child-process body: meshcat's bridge, web page on 127.0.0.1 from ``port`` on."""
    import_meshcat()
    import meshcat.servers.zmqserver as zs

    class LoopbackBridge(zs.ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen

            def listen_loopback(p, **kwargs):
                kwargs.setdefault("address", "127.0.0.1")
                return listen(p, **kwargs)

            app.listen = listen_loopback
            return app

    import socket

    last = min(port + tries, 65536) - 1
    bridge = None
    for p in range(port, last + 1):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", p))
            except OSError:
                continue
        try:  # another process may take the port between the probe and the bind
            bridge = LoopbackBridge(host="127.0.0.1", port=p)
        except OSError:
            continue
        break
    if bridge is None:
        print(f"no free port in {port} … {last} on 127.0.0.1; pass another --port", file=sys.stderr)
        sys.exit(3)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}")
    print(f"port={bridge.fileserver_port}")
    print("ready", flush=True)
    _exit_with_parent(bridge)
    bridge.run()


def _exit_with_parent(bridge) -> None:
    """Stop serving when the process that started us is gone (even if it was SIGKILLed)."""
    import tornado.ioloop

    parent = os.getppid()

    def check():
        if os.getppid() != parent:
            bridge.ioloop.stop()

    tornado.ioloop.PeriodicCallback(check, 500).start()


def main(argv=None) -> None:
    """``python -m flexpin.viz.meshcat_server --port P``: the loopback meshcat server."""
    ap = argparse.ArgumentParser(description="meshcat server on 127.0.0.1 (flexpin)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT)
    ap.add_argument("--tries", type=int, default=PORT_TRIES)
    a = ap.parse_args(argv)
    _serve(a.port, a.tries)


if __name__ == "__main__":
    main()
