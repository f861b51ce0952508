# Copyright 2026 uav_rl_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""ROS command-line parsing and name resolution (rcl semantics), and parameter typing."""

import math

import pytest

from uav_rl_ros.transport.common import ParameterError, resolve_parameters
from uav_rl_ros.transport.ros_args import RosArgsError, expand_topic_name, parse_ros_args


def test_non_ros_args_are_kept_in_order():
    a = parse_ros_args(['prog', '--x', '1', '--ros-args', '-p', 'a:=1', '--', 'tail',
                        '--ros-args', '-r', 'b:=c'])
    assert a.non_ros_args == ['prog', '--x', '1', 'tail']
    assert a.parameter_overrides('/n') == {'a': 1}
    assert [r.match for r in a.remaps] == ['b']


@pytest.mark.parametrize('text, value', [
    ('5', 5), ('-3', -3), ('2.5', 2.5), ('1e3', 1000.0), ('true', True), ('False', False),
    ('yes', True), ('off', False), ('hello', 'hello'), ("'5'", '5'), ('"true"', 'true'),
    ('[1, 2, 3]', [1, 2, 3]), ('[0.5, 1.5]', [0.5, 1.5]), ('[a, b]', ['a', 'b']),
    ('.inf', math.inf), ('/uav/rss', '/uav/rss'),
])
def test_param_values_are_yaml_typed(text, value):
    a = parse_ros_args(['--ros-args', '-p', f'p:={text}'])
    got = a.parameter_overrides('/any')['p']
    assert got == value and type(got) is type(value)


def test_params_file_wildcard_node_and_nested_namespace(tmp_path):
    f = tmp_path / 'params.yaml'
    f.write_text(
        '/**:\n  ros__parameters:\n    a: 1\n    shared: x\n    group:\n      k: 2.0\n'
        '/sim_node:\n  ros__parameters:\n    a: 2\n'
        'uav2:\n  sim_node:\n    ros__parameters:\n      a: 3\n'
        '/**/policy_node:\n  ros__parameters:\n    b: [1.0, 2.0]\n')
    a = parse_ros_args(['--ros-args', '--params-file', str(f)])
    assert a.parameter_overrides('/sim_node') == {'a': 2, 'shared': 'x', 'group.k': 2.0}
    assert a.parameter_overrides('/uav2/sim_node')['a'] == 3
    # '/**' is any number of name tokens, so '/**/policy_node' is policy_node anywhere
    assert a.parameter_overrides('/uav2/policy_node')['b'] == [1.0, 2.0]
    assert a.parameter_overrides('/policy_node')['b'] == [1.0, 2.0]
    assert 'b' not in a.parameter_overrides('/uav2/sim_node')
    assert a.params_files == [str(f)]


def test_later_sources_override_earlier_ones_for_the_same_node_key(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    rate: 1.0\n')
    before = parse_ros_args(['--ros-args', '-p', 'rate:=5.0', '--params-file', str(f)])
    after = parse_ros_args(['--ros-args', '--params-file', str(f), '-p', 'rate:=5.0'])
    assert before.parameter_overrides('/n')['rate'] == 1.0
    assert after.parameter_overrides('/n')['rate'] == 5.0


# (argument list, node) -> what rclpy 7.1.3 (Jazzy) gives the node, measured with a
# source-built Jazzy: the last matching key wins, a node-specific key does not outrank '/**'.
PRECEDENCE = [
    (['-p', 'sim_node:rate:=3', '-p', 'rate:=1'], '/sim_node', {'rate': 1}),
    (['-p', 'rate:=1', '-p', 'sim_node:rate:=3'], '/sim_node', {'rate': 3}),
    (['-p', 'sim_node:rate:=3', '-p', 'rate:=1'], '/policy_node', {'rate': 1}),
    (['--params-file', '{exact_then_all}'], '/sim_node', {'rate': 2}),
    (['--params-file', '{exact_then_all}'], '/uav2/sim_node', {'rate': 2}),
    (['--params-file', '{wild_then_exact}'], '/sim_node', {'rate': 7, 'b': 'wild'}),
    (['--params-file', '{wild_then_exact}'], '/a/b/sim_node', {'rate': 5, 'b': 'wild'}),
    (['--params-file', '{one_token}'], '/uav2/other', {'x': 1}),
    (['--params-file', '{one_token}'], '/other', {}),
    (['--params-file', '{one_token}'], '/a/b/other', {}),
    # keys are kept as written: 'sim_node' (from -p or a file) and '/sim_node' are two keys
    (['--params-file', '{exact_then_all_5_7}', '-p', 'sim_node:rate:=3'], '/sim_node', {'rate': 3}),
    (['--params-file', '{bare_all_slash}'], '/sim_node', {'rate': 9}),
    (['--params-file', '{nested_all_slash}'], '/uav2/sim_node', {'rate': 9}),
]
FILES = {
    'exact_then_all': '/sim_node:\n  ros__parameters:\n    rate: 7\n'
                      '/**:\n  ros__parameters:\n    rate: 2\n',
    'wild_then_exact': '/**/sim_node:\n  ros__parameters:\n    rate: 5\n    b: wild\n'
                       '/sim_node:\n  ros__parameters:\n    rate: 7\n',
    'one_token': '/*/other:\n  ros__parameters:\n    x: 1\n',
    'exact_then_all_5_7': '/sim_node:\n  ros__parameters:\n    rate: 5\n'
                          '/**:\n  ros__parameters:\n    rate: 7\n',
    'bare_all_slash': 'sim_node:\n  ros__parameters:\n    rate: 5\n'
                      '/**:\n  ros__parameters:\n    rate: 7\n'
                      '/sim_node:\n  ros__parameters:\n    rate: 9\n',
    'nested_all_slash': 'uav2:\n  sim_node:\n    ros__parameters:\n      rate: 5\n'
                        '/**:\n  ros__parameters:\n    rate: 7\n'
                        '/uav2/sim_node:\n  ros__parameters:\n    rate: 9\n',
}
BAD_KEYS = ['/sim-node:\n  ros__parameters:\n    rate: 1\n',
            '/ns_*/sim_node:\n  ros__parameters:\n    rate: 1\n',
            '/uav2:\n  /sim_node:\n    ros__parameters:\n      rate: 1\n']


@pytest.mark.parametrize('text', BAD_KEYS)
def test_a_node_key_rcl_refuses_is_one_line(text, tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(text)
    with pytest.raises(RosArgsError, match='is not valid') as err:
        parse_ros_args(['--ros-args', '--params-file', str(f)])
    assert '\n' not in str(err.value)


def test_node_keys_rcl_refuses_are_refused_by_a_sourced_rclpy_too(tmp_path):
    rclpy = pytest.importorskip('rclpy', reason='needs a sourced ROS 2 (rclpy)')
    for i, text in enumerate(BAD_KEYS):
        f = tmp_path / f'bad{i}.yaml'
        f.write_text(text)
        ctx = rclpy.Context()
        with pytest.raises(Exception, match='(?i)parse'):
            rclpy.init(args=['--ros-args', '--params-file', str(f)], context=ctx)


def _precedence_args(args, tmp_path):
    out = []
    for arg in args:
        if arg.startswith('{'):
            f = tmp_path / f'{arg[1:-1]}.yaml'
            f.write_text(FILES[arg[1:-1]])
            arg = str(f)
        out.append(arg)
    return out


@pytest.mark.parametrize('args, node, want', PRECEDENCE)
def test_parameter_precedence_is_rclpys(args, node, want, tmp_path):
    a = parse_ros_args(['--ros-args'] + _precedence_args(args, tmp_path))
    assert a.parameter_overrides(node) == want


def test_parameter_precedence_matches_a_sourced_rclpy(tmp_path):
    """The table above, checked against rclpy itself where a Jazzy is sourced."""
    rclpy = pytest.importorskip('rclpy', reason='needs a sourced ROS 2 (rclpy)')
    from rclpy.node import Node

    for args, node, want in PRECEDENCE:
        ns, name = node.rsplit('/', 1)
        ctx = rclpy.Context()
        rclpy.init(args=['--ros-args'] + _precedence_args(args, tmp_path), context=ctx)
        try:
            n = Node(name, namespace=ns or '/', context=ctx)
            got = {k: v.value for k, v in n._parameter_overrides.items()}
            n.destroy_node()
        finally:
            rclpy.shutdown(context=ctx)
        assert got == want, (args, node)


def test_namespace_and_node_remaps():
    a = parse_ros_args(['--ros-args', '-r', '__ns:=/uav2', '-r', '__node:=sim2',
                        '-r', 'other:__ns:=/elsewhere'])
    assert a.node_name('sim_node') == 'sim2'
    assert a.node_namespace('sim_node') == '/uav2'
    assert a.node_namespace('other') == '/uav2'  # first matching rule wins, as in rcl
    b = parse_ros_args(['--ros-args', '-r', 'policy_node:__node:=p2'])
    assert b.node_name('policy_node') == 'p2' and b.node_name('sim_node') == 'sim_node'
    assert b.node_namespace('sim_node', 'relative') == '/relative'


def test_topic_resolution_and_remaps():
    a = parse_ros_args(['--ros-args', '-r', 'uav/rss:=rss_remapped', '-r',
                        'sim_node:uav/pose:=/abs/pose', '-r', 'policy_node:uav/path:=x',
                        '-r', '~/debug:=/dbg'])
    ns, node = '/uav2', 'sim_node'
    assert a.resolve_topic('uav/rss', node, ns) == '/uav2/rss_remapped'
    assert a.resolve_topic('/uav2/uav/rss', node, ns) == '/uav2/rss_remapped'
    assert a.resolve_topic('/uav/rss', node, ns) == '/uav/rss'
    assert a.resolve_topic('uav/pose', node, ns) == '/abs/pose'
    assert a.resolve_topic('uav/path', node, ns) == '/uav2/uav/path'
    assert a.resolve_topic('~/debug', node, ns) == '/dbg'
    assert a.resolve_topic('~', node, ns) == '/uav2/sim_node'
    assert expand_topic_name('{node}/x', 'n', '/') == '/n/x'
    assert expand_topic_name('chatter', 'n', '/') == '/chatter'


@pytest.mark.parametrize('name', ['', 'a//b', 'a/', '1abc', 'a b', '~x', '{bogus}/x'])
def test_bad_topic_names(name):
    with pytest.raises(RosArgsError):
        expand_topic_name(name, 'n', '/')


@pytest.mark.parametrize('argv, fragment', [
    (['--ros-args', '-p', 'rate'], "'rate'"),
    (['--ros-args', '-p', '9x:=1'], "'9x'"),
    (['--ros-args', '-p', 'a:=[1, 2'], "'[1, 2'"),
    (['--ros-args', '-p', 'a:=[1, 2.5]'], 'mixes'),
    (['--ros-args', '-p'], '-p'),
    (['--ros-args', '--params-file', '/no/such/file.yaml'], '/no/such/file.yaml'),
    (['--ros-args', '-r', '__ns:=relative'], "'__ns:=relative'"),
    (['--ros-args', '-r', '__node:=bad-name'], "'bad-name'"),
    (['--ros-args', '-r', 'a:=b//c'], "'a:=b//c'"),
    (['--ros-args', '-r', 'nothing'], "'nothing'"),
    (['--ros-args', '--log-level', 'loud'], "'loud'"),
    (['--ros-args', '--unknown-flag'], "'--unknown-flag'"),
])
def test_bad_input_raises_one_line_naming_the_value(argv, fragment):
    with pytest.raises(RosArgsError) as info:
        parse_ros_args(argv)
    text = str(info.value)
    assert fragment in text and '\n' not in text


@pytest.mark.parametrize('content, fragment', [
    ('/**:\n  ros__parameters:\n    a: [1, 2\n', 'malformed YAML'),
    ('- just\n- a list\n', 'top level'),
    ('/**:\n  not_params: {}\n', 'no ros__parameters'),
    ('/**:\n  not_params:\n    a: 1\n', "'a'"),
    ('/**:\n  ros__parameters:\n    a:\n', "'a'"),
    ('/**:\n  ros__parameters:\n    a: [1, x]\n', 'mixes'),
    ('? [a, b]\n: {ros__parameters: {x: 1}}\n', 'node name must be a plain name'),
    ('/sim_node:\n  ros__parameters:\n    ? [a]\n    : 1\n', 'parameter name must be a plain name'),
    ('uav2:\n  ros__parameters: {a: 1}\n  sim_node:\n    ros__parameters: {a: 2}\n', 'side by side'),
])
def test_bad_params_files(tmp_path, content, fragment):
    f = tmp_path / 'bad.yaml'
    f.write_text(content)
    with pytest.raises(RosArgsError) as info:
        parse_ros_args(['--ros-args', '--params-file', str(f)])
    assert fragment in str(info.value) and str(f) in str(info.value)


def test_log_levels():
    a = parse_ros_args(['--ros-args', '--log-level', 'DEBUG', '--log-level', 'sim_node:=warn'])
    assert a.node_log_level('sim_node') == 'warn'
    assert a.node_log_level('other') == 'debug'


def test_parameter_typing_and_validation():
    defaults = {'rate': 10.0, 'k': 3, 'on': True, 'name': 'a', 'ws': [1.0, 2.0], 'any': []}
    got = resolve_parameters(defaults, {'rate': 5, 'ws': [1, 2.5], 'any': ['x']})
    assert got == {'rate': 5.0, 'k': 3, 'on': True, 'name': 'a', 'ws': [1.0, 2.5],
                   'any': ['x']}
    assert type(got['rate']) is float and all(type(w) is float for w in got['ws'])
    for overrides, fragment in [({'rate': 'fast'}, "'rate' = 'fast'"),
                                ({'k': 2.5}, "'k' = 2.5"),
                                ({'on': 1}, "'on' = 1"),
                                ({'name': 5}, "'name' = 5"),
                                ({'ws': ['a']}, "'ws'"),
                                ({'rate': True}, "'rate' = True")]:
        with pytest.raises(ParameterError) as info:
            resolve_parameters(defaults, overrides)
        assert fragment in str(info.value)

    def positive(values):
        return None if values['rate'] > 0 else f"parameter 'rate' = {values['rate']}: must be > 0"

    with pytest.raises(ParameterError, match="'rate' = -1.0: must be > 0"):
        resolve_parameters({'rate': 1.0}, {'rate': -1}, positive)
    assert resolve_parameters({'rate': 1.0}, {}, positive) == {'rate': 1.0}


@pytest.mark.parametrize('node', ['sim_node', 'policy_node', 'trainer_node'])
def test_the_shipped_params_files_apply_to_their_node_in_any_namespace(node, tmp_path):
    import yaml

    from uav_rl_ros.launch_local import node_commands
    from uav_rl_ros.scenarios import config_dir

    path = config_dir() / f'{node}.yaml'
    want = next(iter(yaml.safe_load(path.read_text()).values()))['ros__parameters']
    a = parse_ros_args(['--ros-args', '--params-file', str(path)])
    for fqn in (f'/{node}', f'/uav2/{node}', f'/a/b/{node}'):
        assert a.parameter_overrides(fqn) == want
    assert a.parameter_overrides('/uav2/replay_node') == {}
    # uav-rl launch --namespace /uav3 hands each node the same values under its own name
    argv = node_commands([node], [], '/uav3', None, tmp_path)[node]
    written = yaml.safe_load(open(argv[argv.index('--params-file') + 1]))
    assert written == {f'/uav3/{node}': {'ros__parameters': want}}


def test_a_launchers_params_file_keyed_by_the_bare_node_name_applies_under_a_namespace(tmp_path):
    from uav_rl_ros.launch_local import node_commands

    import yaml

    (tmp_path / 'sim_node.yaml').write_text('/sim_node:\n  ros__parameters:\n    seed: 4\n'
                                            '/**:\n  ros__parameters:\n    episodes: 2\n'
                                            '/other_node:\n  ros__parameters:\n    seed: 9\n')
    argv = node_commands(['sim_node'], [('sim_node', 'seed:=5')], '/uav3', tmp_path,
                         tmp_path)['sim_node']
    written = yaml.safe_load(open(argv[argv.index('--params-file') + 1]))
    assert written == {'/uav3/sim_node': {'ros__parameters': {'seed': 5, 'episodes': 2}}}


def test_the_launcher_reads_nested_node_names_and_refuses_bad_ones(tmp_path):
    from uav_rl_ros.commands.common import CliError
    from uav_rl_ros.launch_local import node_commands

    import yaml

    (tmp_path / 'sim_node.yaml').write_text('uav3:\n  sim_node:\n    ros__parameters:\n      seed: 4\n')
    argv = node_commands(['sim_node'], [], '/uav3', tmp_path, tmp_path)['sim_node']
    written = yaml.safe_load(open(argv[argv.index('--params-file') + 1]))
    assert written == {'/uav3/sim_node': {'ros__parameters': {'seed': 4}}}
    (tmp_path / 'sim_node.yaml').write_text('/sim-node:\n  ros__parameters:\n    seed: 4\n')
    with pytest.raises(CliError, match="'/sim-node' is not valid"):
        node_commands(['sim_node'], [], '', tmp_path, tmp_path)


def test_a_node_is_addressed_by_keys_naming_it_and_by_p_even_when_a_file_repeats_it(tmp_path):
    f = tmp_path / 'fleet.yaml'
    f.write_text('/**:\n  ros__parameters:\n    robot_id: 1\n    frobnicate: 2\n'
                 '/uav2/*:\n  ros__parameters:\n    shared: 3\n'
                 '/**/sim_node:\n  ros__parameters:\n    episods: 1\n')
    a = parse_ros_args(['--ros-args', '--params-file', str(f)])
    # the shipped files' form (/**/sim_node) names the node; /** and /uav2/* do not
    assert a.addressed_names('/uav2/sim_node') == {'episods'}
    b = parse_ros_args(['--ros-args', '-p', 'frobnicate:=1', '--params-file', str(f)])
    assert b.addressed_names('/sim_node') == {'episods', 'frobnicate'}


def test_the_launchers_reader_refuses_ros__parameters_beside_node_names():
    from uav_rl_ros.param_files import node_entries

    with pytest.raises(ValueError, match='only entry'):
        node_entries({'uav2': {'ros__parameters': {'a': 1}, 'sim_node': {'ros__parameters': {}}}})


def test_the_clock_topic_of_a_launch_is_an_absolute_name_and_remaps_every_node(tmp_path):
    from uav_rl_ros.commands.common import CliError
    from uav_rl_ros.launch_local import node_commands
    from uav_rl_ros.param_files import clock_remapping

    assert clock_remapping('/clock') == []
    assert clock_remapping('/uav2/clock') == [('/clock', '/uav2/clock')]
    for bad in ('clock', '/uav2/', '/2uav/clock', '/uav 2/clock', '', '/', '//clock'):
        with pytest.raises(ValueError, match='not an absolute ROS topic name'):
            clock_remapping(bad)
    cmds = node_commands(['sim_node', 'policy_node'], [], '/uav2', None, tmp_path, '/uav2/clock')
    for argv in cmds.values():
        assert argv[argv.index('/clock:=/uav2/clock') - 1] == '-r' and '__ns:=/uav2' in argv
    assert '/clock:=' not in ' '.join(node_commands(['sim_node'], [], '', None, tmp_path)['sim_node'])
    with pytest.raises(CliError, match="--clock-topic: clock topic 'x' is not"):
        node_commands(['sim_node'], [], '', None, tmp_path, 'x')


def test_a_node_that_ignores_the_stop_is_killed_after_the_stop_timeout(monkeypatch, capsys):
    """Once stopping, uav-rl launch waited for sim_node without a deadline: a node stuck in
    its teardown kept it (and every further Ctrl-C) forever."""
    import os
    import signal
    import sys
    import threading
    import time

    from uav_rl_ros import launch_local

    monkeypatch.setattr(launch_local, 'STOP_TIMEOUT_S', 1.0)
    deaf = 'import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)'
    polite = 'import time\ntry:\n    time.sleep(60)\nexcept KeyboardInterrupt:\n    pass'
    cmds = {'sim_node': [sys.executable, '-c', deaf], 'policy_node': [sys.executable, '-c', polite]}
    threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
    t0 = time.monotonic()
    rc = launch_local.launch(cmds)
    assert time.monotonic() - t0 < 8
    assert rc == -signal.SIGKILL
    assert 'did not stop within 1 s of the signal; killed' in capsys.readouterr().err
