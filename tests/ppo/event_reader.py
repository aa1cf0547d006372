"""A TensorBoard event-file reader for the tests: TFRecord framing (length, masked CRC-32C of the
length, the Event proto, masked CRC-32C of the data), and TensorBoard's purge rule (a START
session log at step p drops the events logged before it at steps >= p)."""

import pathlib
import struct

from tensorboardX.proto import event_pb2
from tensorboardX.record_writer import masked_crc32c


def read_events(path):
  data = pathlib.Path(path).read_bytes()
  events, offset = [], 0
  while offset < len(data):
    header = data[offset:offset + 8]
    (length,) = struct.unpack("<Q", header)
    (length_crc,) = struct.unpack("<I", data[offset + 8:offset + 12])
    assert length_crc == masked_crc32c(header), f"{path}: corrupt length at {offset}"
    body = data[offset + 12:offset + 12 + length]
    (body_crc,) = struct.unpack("<I", data[offset + 12 + length:offset + 16 + length])
    assert body_crc == masked_crc32c(body), f"{path}: corrupt record at {offset}"
    events.append(event_pb2.Event.FromString(body))
    offset += 16 + length
  return events


def read_scalars(run_dir):
  """{tag: {step: value}} of every event file of a run, in the order they were written."""
  scalars = {}
  paths = sorted(pathlib.Path(run_dir).glob("events.out.tfevents.*"), key=lambda p: p.stat().st_mtime_ns)
  for path in paths:
    for event in read_events(path):
      if event.HasField("session_log") and event.session_log.status == event_pb2.SessionLog.START:
        for values in scalars.values():
          for step in [s for s in values if s >= event.step]:
            del values[step]
      for value in event.summary.value:
        scalars.setdefault(value.tag, {})[event.step] = value.simple_value
  return scalars
