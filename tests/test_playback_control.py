"""Playback control (pause, rate, seek, play next, burst): the core, and the replay node's
services and parameters as a real process (std_srvs/Trigger and rcl_interfaces parameters)."""

import time

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from sapientino_bag.playback import PlaybackWindow, windows_from
from sapientino_bag.playback_control import PlaybackControl
from run_sh_bag import finished, wait_answered
from test_episode_index import S, T0, stepped_bag


def test_pause_steps_rate_and_seek_in_bag_time():
    control = PlaybackControl(T0, rate=1.0, paused=False, now=100.0)
    assert control.due(T0 + 2 * S, 100.5) == 1.5
    control.pause(101.0)
    assert control.bag_time(150.0) == T0 + S          # bag time stands still
    assert control.due(T0 + 2 * S, 150.0) is None
    assert control.step(2) and control.due(T0 + 2 * S, 150.0) == 0.0
    assert control.bag_time(150.0) == T0 + 2 * S        # moved to the message let out
    assert control.due(T0 + 3 * S, 150.0, message=False) == 0.0 and control.steps == 1
    control.set_rate(4.0, 150.0)
    control.resume(200.0)
    assert control.due(T0 + 7 * S, 200.0) == 1.0        # 4 s of bag time at 4x
    assert not control.step(1)                          # only while paused
    control.seek(T0 + 9 * S)
    assert control.seek_pending and control.take_seek() == T0 + 9 * S
    assert not control.seek_pending
    windows = [PlaybackWindow(T0, T0 + 5 * S), PlaybackWindow(T0 + 6 * S, T0 + 8 * S)]
    assert windows_from(windows, T0 + 7 * S) == [PlaybackWindow(T0 + 7 * S, T0 + 8 * S)]
    assert windows_from(windows, T0 - S) == windows and windows_from(windows, T0 + 9 * S) == []


def parameter(name, value):
    if isinstance(value, float):
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    else:
        v = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    return SetParameters.Request(parameters=[Parameter(name=name, value=v)])


def test_replay_control_services_and_parameters(ros_graph, tmp_path):
    """4 episodes of 6 steps, 1 s per step: colour then dfa/step each second."""
    g = ros_graph
    stepped_bag(tmp_path / 'bag')
    records = g.collect(Float64MultiArray, '/dfa/step', 100)
    colours = g.collect(String, '/colour', 100)
    clients = {name: g.node.create_client(Trigger, f'/replay/{name}')
               for name in ('is_paused', 'play_next', 'resume', 'pause')}
    set_parameters = g.node.create_client(SetParameters, '/replay/set_parameters')
    player = g.start_node('replay', 'sapientino_bag', 'replay', [
        str(tmp_path / 'bag'), '--start-paused', '--wait-for-subscribers', '1'])
    wait_answered(g, clients['is_paused'])

    def rows():
        return [(int(r.data[0]), int(r.data[1])) for r in records]

    def set_param(name, value):
        return g.call(set_parameters, parameter(name, value)).results[0]

    # play next: one message at a time while paused (colour, then the step record)
    for _ in range(2):
        assert g.call(clients['play_next'], Trigger.Request()).success
    g.spin_until(lambda: rows() == [(1, 0)] and len(colours) == 1, 10, 'two messages')
    # burst N
    assert set_param('burst', 4).successful
    g.spin_until(lambda: rows() == [(1, 0), (1, 1), (1, 2)] and len(colours) == 3, 10,
                 'the burst')
    # seek to an episode: that episode's messages next
    assert set_param('seek_episode', 3).successful
    assert g.call(clients['play_next'], Trigger.Request()).success
    assert g.call(clients['play_next'], Trigger.Request()).success
    g.spin_until(lambda: rows()[-1:] == [(3, 0)], 10, 'episode 3 after the seek')
    # seek to a time: 19 s from the start is episode 4, step 1 (its colour, then its record)
    assert set_param('seek', 19.0).successful
    assert set_param('burst', 2).successful
    g.spin_until(lambda: rows()[-1:] == [(4, 1)], 10, 'the step at 19 s')
    # bad values are refused with a reason, nothing changes
    refused = set_param('rate', -1.0)
    assert not refused.successful and 'rate must be > 0' in refused.reason
    assert 'not in the bag' in set_param('seek', 99.0).reason
    assert 'no episode 9' in set_param('seek_episode', 9).reason
    # resume; then the rate: the rest of the last 4 s of bag time at 8x
    assert g.call(clients['resume'], Trigger.Request(), resend_every=2.0).message == 'playing'
    assert not g.call(clients['play_next'], Trigger.Request()).success    # not paused
    assert set_param('rate', 8.0).successful
    started = time.monotonic()
    g.spin_until(lambda: rows()[-1:] == [(4, 5)], 10, 'the last record')
    assert time.monotonic() - started < 2.0       # about 3.5 s at 1x
    g.spin_until(lambda: player.popen.poll() is not None, 20, 'the replay to end')
    assert player.popen.returncode == 0
    finished(g, player)
    assert rows()[-4:] == [(4, 2), (4, 3), (4, 4), (4, 5)]
