#!/usr/bin/env python3
"""OctoPrint's virtual printer behind a pty: the G-code gantry tests' firmware.

OctoPrint (AGPL) is installed into the venv and used as a library, never
copied: this script builds its `VirtualPrinter` outside the OctoPrint server
(settings in a scratch folder) and pumps bytes between a pty master and the
printer's `write` / `readline`. The slave side is the "serial port" the Rust
adapter opens; its path is printed as the first line on stdout.

  virtual_printer_pty.py [--set KEY=JSON ...] [--log FILE]

- `--set` overrides one of the plugin's settings (`commandBuffer=2`,
  `sendBusy=true`, `busyInterval=0.2`, `simulateReset=false`, ...).
- `--log` appends every line the host sent, as bytes (repr), one a line,
  flushed at once: tests assert what the printer received.
- Each line on stdin is handed to the printer as if the host had sent it,
  between two host lines (never inside one): the tests inject `!!DEBUG:...`
  faults this way without the adapter sending them. The script exits when
  stdin closes, so a test that dies takes its peer with it.
"""

import argparse
import json
import os
import sys
import tempfile
import threading
import tty


def build_printer(overrides, workdir):
    import octoprint.plugin
    import octoprint.settings
    from octoprint.plugins.virtual_printer import VirtualPrinterPlugin
    from octoprint.plugins.virtual_printer.virtual import VirtualPrinter

    settings = octoprint.settings.settings(init=True, basedir=workdir)
    # VirtualPrinter looks up custom-action hooks: an empty plugin manager.
    octoprint.plugin.plugin_manager(
        init=True, plugin_folders=[], plugin_entry_points=[], plugin_bases=[]
    )
    defaults = VirtualPrinterPlugin().get_settings_defaults()
    for key, value in overrides.items():
        if key not in defaults:
            raise SystemExit(f"virtual_printer_pty: unknown setting {key!r}")
        defaults[key] = value
    plugin_settings = octoprint.plugin.plugin_settings(
        "virtual_printer", defaults=defaults, settings=settings
    )
    data = os.path.join(workdir, "virtual_printer")
    os.makedirs(data, exist_ok=True)
    # The read timeout also caps how long one simulated move may sleep
    # (longer ones are cut to whole timeouts): 1 s keeps moves honest.
    return VirtualPrinter(plugin_settings, None, data_folder=data, read_timeout=1.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON")
    ap.add_argument("--log")
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = json.loads(value)

    workdir = tempfile.mkdtemp(prefix="virtual-printer-")
    printer = build_printer(overrides, workdir)
    master, slave = os.openpty()
    tty.setraw(slave)
    # The slave stays open here too, so the adapter may close and reopen it.
    log = open(args.log, "ab", buffering=0) if args.log else None
    lock = threading.Lock()
    partial = bytearray()  # the host's unfinished line
    pending = []  # injected lines waiting for the host's line to end

    def to_printer(data):
        while data:
            n = printer.write(data)
            data = data[n:] if n else data

    def host_to_printer():
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                return
            if not chunk:
                return
            with lock:
                for b in chunk:
                    partial.append(b)
                    if b == 0x0A:
                        line = bytes(partial)
                        partial.clear()
                        if log:
                            log.write(repr(line).encode() + b"\n")
                        to_printer(line)
                        while pending:
                            to_printer(pending.pop(0))

    def printer_to_host():
        while True:
            try:
                out = printer.readline()
            except Exception:
                # drop_connection: the printer raises; the cable is gone.
                os._exit(3)
            if out:
                # The printer's lines come without their line ending.
                os.write(master, out if out.endswith(b"\n") else out + b"\n")

    threading.Thread(target=host_to_printer, daemon=True).start()
    threading.Thread(target=printer_to_host, daemon=True).start()
    print(os.ttyname(slave), flush=True)
    for text in sys.stdin:
        line = text.strip().encode() + b"\n"
        with lock:
            if log:
                log.write(b"# injected " + repr(line).encode() + b"\n")
            if partial:
                pending.append(line)
            else:
                to_printer(line)
    os._exit(0)


if __name__ == "__main__":
    main()
