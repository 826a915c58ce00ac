"""``metadata.yaml`` of a bag folder: rosbag2_bagfile_information, version 9 (ROS 2 Jazzy).

No ROS here. Field names and layout follow rosbag2_storage's yaml.hpp; the topic QoS is the
version-9 sequence of profiles (see :mod:`sapientino_bag.qos_profile`). Times are integer
nanoseconds (``starting_time`` since the Unix epoch).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from sapientino_bag import rosbag2_yaml
from sapientino_bag.errors import BagError
from sapientino_bag.qos_profile import QosProfile, load_profiles

METADATA_FILE = 'metadata.yaml'
VERSION = 9
ROS_DISTRO = 'jazzy'


@dataclass
class TopicInformation:
    name: str
    type: str
    serialization_format: str = 'cdr'
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ''
    message_count: int = 0


@dataclass
class FileInformation:
    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


@dataclass
class BagMetadata:
    storage_identifier: str = 'mcap'
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0
    topics: list[TopicInformation] = field(default_factory=list)
    files: list[FileInformation] = field(default_factory=list)
    # rosbag2's MCAP plugin compresses chunks inside the file ("storage" compression), which
    # metadata.yaml does not record: these two stay '' as in `ros2 bag record -s mcap`.
    compression_format: str = ''
    compression_mode: str = ''
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO
    version: int = VERSION

    @property
    def end_time_ns(self) -> int:
        return self.starting_time_ns + self.duration_ns

    def to_rosbag2(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping (rosbag2's key order)."""
        return {
            'version': self.version,
            'storage_identifier': self.storage_identifier,
            'duration': {'nanoseconds': self.duration_ns},
            'starting_time': {'nanoseconds_since_epoch': self.starting_time_ns},
            'message_count': self.message_count,
            'topics_with_message_count': [{
                'topic_metadata': {
                    'name': t.name,
                    'type': t.type,
                    'serialization_format': t.serialization_format,
                    'offered_qos_profiles': [p.to_rosbag2() for p in t.offered_qos_profiles],
                    'type_description_hash': t.type_description_hash,
                },
                'message_count': t.message_count,
            } for t in self.topics],
            'compression_format': self.compression_format,
            'compression_mode': self.compression_mode,
            'relative_file_paths': [f.path for f in self.files],
            'files': [{
                'path': f.path,
                'starting_time': {'nanoseconds_since_epoch': f.starting_time_ns},
                'duration': {'nanoseconds': f.duration_ns},
                'message_count': f.message_count,
            } for f in self.files],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': self.ros_distro,
        }

    @classmethod
    def from_rosbag2(cls, info: dict) -> 'BagMetadata':
        """Parse a ``rosbag2_bagfile_information`` mapping (KeyError/TypeError if malformed)."""
        version = int(info['version'])
        topics = []
        for entry in info.get('topics_with_message_count') or []:
            meta = entry['topic_metadata']
            qos = meta.get('offered_qos_profiles') or []
            topics.append(TopicInformation(
                name=meta['name'], type=meta['type'],
                serialization_format=meta.get('serialization_format', 'cdr'),
                offered_qos_profiles=load_profiles(qos),
                type_description_hash=meta.get('type_description_hash') or '',
                message_count=int(entry.get('message_count', 0))))
        files = [FileInformation(
            path=f['path'],
            starting_time_ns=int(f['starting_time']['nanoseconds_since_epoch']),
            duration_ns=int(f['duration']['nanoseconds']),
            message_count=int(f['message_count'])) for f in info.get('files') or []]
        if not files:
            files = [FileInformation(path=p) for p in info.get('relative_file_paths') or []]
        return cls(
            storage_identifier=info['storage_identifier'],
            starting_time_ns=int(info['starting_time']['nanoseconds_since_epoch']),
            duration_ns=int(info['duration']['nanoseconds']),
            message_count=int(info['message_count']),
            topics=topics, files=files,
            compression_format=info.get('compression_format') or '',
            compression_mode=info.get('compression_mode') or '',
            custom_data={str(k): str(v) for k, v in (info.get('custom_data') or {}).items()},
            ros_distro=info.get('ros_distro') or '',
            version=version)

    def dump(self) -> str:
        """YAML text of the mapping alone (what rosbag2 stores in the MCAP metadata record)."""
        return rosbag2_yaml.dump(self.to_rosbag2())


def write_metadata(folder: Path, metadata: BagMetadata) -> Path:
    """Write ``folder/metadata.yaml`` atomically (a reader never sees half a file)."""
    path = Path(folder) / METADATA_FILE
    text = rosbag2_yaml.dump({'rosbag2_bagfile_information': metadata.to_rosbag2()}) + '\n'
    tmp = path.with_suffix('.yaml.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def read_metadata(folder: Path) -> BagMetadata:
    """Read ``folder/metadata.yaml``; BagError naming the file and the problem otherwise."""
    path = Path(folder) / METADATA_FILE
    try:
        node = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise BagError(path, 'no such file') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BagError(path, f'cannot read: {exc}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise BagError(path, f'not valid YAML{where}') from None
    if not isinstance(node, dict) or 'rosbag2_bagfile_information' not in node:
        raise BagError(path, 'no rosbag2_bagfile_information mapping')
    try:
        return BagMetadata.from_rosbag2(node['rosbag2_bagfile_information'])
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(path, f'malformed rosbag2_bagfile_information ({exc!r})') from None
