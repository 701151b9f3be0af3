#!/usr/bin/env python3
"""Reads a vservo MCAP log as far as it goes, also when it was cut short.

A log whose writer was killed (SIGKILL, power loss) has no summary and no footer, and its last
chunk is still open (its length is the placeholder 2**64 - 1). ``mcap.reader.make_reader(f)``
looks for the footer and yields no message at all. Read as a stream, with
``NonSeekingReader(f).iter_messages(log_time_order=False)``, it yields every message up to the
writer's last flush, then raises at the open chunk: catch that.

    python3 clients/python/read_cut_log.py runs/<run>/run.mcap

prints one JSON line: the messages read per topic, the last cycle record read, and why the
reading stopped (``"cut"``: the exception, or null for a complete log). Needs the pinned
``mcap`` of requirements.txt.
"""

import json
import sys
from collections import Counter

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader


def read_log(path):
    """(messages per topic, the last /vservo/cycle record or None, the error that ended the
    reading or None) of the MCAP log at ``path``."""
    topics = Counter()
    last_cycle = None
    cut = None
    with open(path, "rb") as f:
        try:
            for _schema, channel, message in NonSeekingReader(f).iter_messages(
                log_time_order=False
            ):
                topics[channel.topic] += 1
                if channel.topic == "/vservo/cycle":
                    last_cycle = message.data
        except McapError as e:  # the open chunk of a cut log, or a record cut in two
            cut = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
    return topics, (json.loads(last_cycle) if last_cycle else None), cut


def main():
    if len(sys.argv) != 2:
        sys.exit(f"usage: {sys.argv[0]} LOG.mcap")
    topics, last, cut = read_log(sys.argv[1])
    print(
        json.dumps(
            {
                "file": sys.argv[1],
                "messages": sum(topics.values()),
                "topics": dict(topics),
                "last_cycle": last and {"cycle": last["cycle"], "t_s": last["t_s"]},
                "cut": cut,
            }
        )
    )
    if cut:
        print(f"{sys.argv[1]}: cut short, read to its last flush ({cut})", file=sys.stderr)


if __name__ == "__main__":
    main()
