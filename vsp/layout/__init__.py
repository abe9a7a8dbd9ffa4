"""The recorded layout: what a vsp recording holds, defined once for every writer and reader.

- :mod:`~vsp.layout.topics`: topic names, frame ids, the schema of each topic;
- :mod:`~vsp.layout.schemas`: the JSON schemas embedded in recordings (every key declared);
- :mod:`~vsp.layout.payloads`: the builders of the JSON messages and their readers;
- :mod:`~vsp.layout.foxglove`: the Foxglove (protobuf) messages, encoded and decoded;
- :mod:`~vsp.layout.version`: the layout version in the file's metadata, and what a reader accepts.

The Recorder (:mod:`vsp.recorder`) writes through it (the live loop's recording tap and replay alike), the
readers of :mod:`vsp.analysis` read through it. ``docs/recording.md`` describes the layout for people.
"""
