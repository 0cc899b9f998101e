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
- `--rx-buffer N` (default 128, Marlin's `RX_BUFFER_SIZE`; 0: unbounded)
  puts a Marlin-like receive buffer in front of the printer: a ring of N
  bytes that holds N - 1, filled as bytes arrive and emptied a line at a
  time when the printer takes its next command. Bytes that arrive while it
  is full are dropped, as Marlin drops them. The log gets `# rx-high K`
  each time the bytes pending in it reach a new high (K), and
  `# rx-dropped K` for every dropped byte (K so far).
- The emergency parser follows the `EMERGENCY_PARSER` capability that
  `M115` reports (`--set 'capabilities={"EMERGENCY_PARSER": false}'`):
  with it, `M410` (drop the planned moves) and `M112` (kill) act the moment
  their line ends in the receive buffer, as Marlin's does; without it they
  wait their turn in the buffer like any command. Either way `M410` drops
  the planned moves when it runs (the stock virtual printer ignores it).
  When a stop's line ends, `# stop-behind K` logs the K whole lines still
  ahead of it in the receive buffer.
- Each line on stdin is handed to the printer as if the host had sent it,
  between two host lines (never inside one): the tests inject `!!DEBUG:...`
  faults this way without the adapter sending them. The script exits when
  stdin closes, so a test that dies takes its peer with it.
"""

import argparse
import json
import os
import re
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


# A stop's line as the emergency parser sees it: an optional line number,
# the command, an optional checksum.
STOP_LINE = re.compile(rb"^\s*(?:N\d+\s*)?(M410|M112)\b[^\n]*$")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON")
    ap.add_argument("--log")
    ap.add_argument("--rx-buffer", type=int, default=128)
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = json.loads(value)

    workdir = tempfile.mkdtemp(prefix="virtual-printer-")
    printer = build_printer(overrides, workdir)
    emergency_parser = bool(
        overrides.get("capabilities", {}).get("EMERGENCY_PARSER", True)
    )

    def quick_stop(_data=None):
        # Marlin's M410: the planned moves are dropped (the one under way
        # runs out: the simulation cannot cut a sleep short).
        printer._clearQueue(printer.buffered)

    printer._gcode_M410 = quick_stop
    master, slave = os.openpty()
    tty.setraw(slave)
    # The slave stays open here too, so the adapter may close and reopen it.
    log = open(args.log, "ab", buffering=0) if args.log else None
    log_lock = threading.Lock()

    def note(text):
        if log:
            with log_lock:
                log.write(text)

    ready = threading.Condition()
    rx = bytearray()  # the receive buffer: bytes not yet taken as a command
    capacity = args.rx_buffer - 1 if args.rx_buffer > 0 else None
    counts = {"high": 0, "dropped": 0}
    partial = bytearray()  # the host's unfinished line, as stored
    pending = []  # injected lines waiting for the host's line to end

    def to_printer(data):
        while data:
            n = printer.write(data)
            data = data[n:] if n else data

    def host_to_buffer():
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                return
            if not chunk:
                return
            with ready:
                for b in chunk:
                    if capacity is not None and len(rx) >= capacity:
                        counts["dropped"] += 1
                        note(b"# rx-dropped %d\n" % counts["dropped"])
                        continue
                    if b == 0x0A:
                        line = bytes(partial)
                        partial.clear()
                        note(repr(line + b"\n").encode() + b"\n")
                        m = STOP_LINE.match(line)
                        if m:
                            note(b"# stop-behind %d\n" % rx.count(b"\n"))
                            if emergency_parser:
                                if m.group(1) == b"M410":
                                    quick_stop()
                                else:
                                    printer._kill()
                    else:
                        partial.append(b)
                    rx.append(b)
                    if len(rx) > counts["high"]:
                        counts["high"] = len(rx)
                        note(b"# rx-high %d\n" % len(rx))
                ready.notify_all()

    def buffer_to_printer():
        # The printer takes its next command once it has read the last one.
        while True:
            with ready:
                while True:
                    idle = printer.incoming is not None and printer.incoming.qsize() == 0
                    if idle and pending:
                        line = pending.pop(0)
                        break
                    nl = rx.find(b"\n")
                    if idle and nl >= 0:
                        line = bytes(rx[: nl + 1])
                        del rx[: nl + 1]
                        break
                    # The printer's queue empties without telling: look again soon.
                    ready.wait(0.002)
            to_printer(line)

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

    threading.Thread(target=host_to_buffer, daemon=True).start()
    threading.Thread(target=buffer_to_printer, daemon=True).start()
    threading.Thread(target=printer_to_host, daemon=True).start()
    print(os.ttyname(slave), flush=True)
    for text in sys.stdin:
        line = text.strip().encode() + b"\n"
        note(b"# injected " + repr(line).encode() + b"\n")
        with ready:
            pending.append(line)
            ready.notify_all()
    os._exit(0)


if __name__ == "__main__":
    main()
