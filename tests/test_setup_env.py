"""How the set-up finds a CPython 3.11 (scripts/setup_env.sh, _sapi_find_python).

Each case runs the real shell function with a fake PATH: fake interpreters that report a
version, a fake uv that finds or installs one, a fake pip that installs the fake uv. Nothing is
downloaded; the point is the decision logic and what it tells the user.
"""

import os
import shutil
import subprocess
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOLS = ('bash', 'sh', 'cat', 'cp', 'uname', 'dirname', 'mkdir', 'chmod', 'sha256sum', 'cut')


def fake_python(path: Path, version: str, pip: bool = False) -> Path:
    """A script answering the version probe (and, with ``pip``, installing a fake uv)."""
    pip_part = ''
    if pip:
        pip_part = textwrap.dedent('''\
            if [ "$1" = "-m" ] && [ "$2" = "pip" ]; then
              if [ "$3" = "--version" ]; then echo "pip 23"; exit 0; fi
              target=""; prev=""
              for a in "$@"; do [ "$prev" = "--target" ] && target="$a"; prev="$a"; done
              mkdir -p "$target/bin"
              cp "$FAKE_UV_TEMPLATE" "$target/bin/uv"; chmod +x "$target/bin/uv"
              echo "$target" >> "$FAKE_LOG.pip"; exit 0
            fi
            ''')
    path.write_text('#!/bin/bash\n' + pip_part +
                    f'if [ "$1" = "-c" ]; then echo "{version}"; exit 0; fi\nexit 3\n')
    path.chmod(0o755)
    return path


def fake_uv(path: Path, python: Path | None, installs: Path | None = None) -> Path:
    """``uv python find`` prints ``python`` if it exists; ``uv python install`` creates it from
    ``installs`` (a fake 3.11)."""
    find = f'if [ -x "{python}" ]; then echo "{python}"; exit 0; fi; exit 2' if python else 'exit 2'
    install = (f'cp "{installs}" "{python}"; chmod +x "{python}"; exit 0' if installs and python
               else 'echo "error: no download source" >&2; exit 1')
    path.write_text(textwrap.dedent(f'''\
        #!/bin/bash
        echo "$@" >> "$FAKE_LOG.uv"
        if [ "$1 $2" = "python find" ]; then {find}; fi
        if [ "$1 $2" = "python install" ]; then {install}; fi
        exit 9
        '''))
    path.chmod(0o755)
    return path


@pytest.fixture
def sandbox(tmp_path):
    """A copy of the set-up script in a fake project root and a PATH holding only basic tools."""
    root = tmp_path / 'project'
    (root / 'scripts').mkdir(parents=True)
    shutil.copy(ROOT / 'scripts' / 'setup_env.sh', root / 'scripts' / 'setup_env.sh')
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    for tool in TOOLS:
        os.symlink(shutil.which(tool), bin_dir / tool)
    return root, bin_dir, tmp_path


def find_python(root: Path, bin_dir: Path, tmp: Path, **env):
    base = {'PATH': str(bin_dir), 'HOME': str(tmp), 'FAKE_LOG': str(tmp / 'log'),
            'SAPI_OS_RELEASE': str(tmp / 'os-release')}
    base.update(env)
    return subprocess.run(['bash', '-c', 'source scripts/setup_env.sh && _sapi_find_python'],
                          cwd=root, env=base, capture_output=True, text=True, timeout=30)


def test_sapi_python_that_is_3_11_wins(sandbox):
    root, bin_dir, tmp = sandbox
    py = fake_python(tmp / 'my_python', '3.11')
    fake_python(bin_dir / 'python3.11', '3.11')
    out = find_python(root, bin_dir, tmp, SAPI_PYTHON=str(py))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(py)


def test_sapi_python_of_another_version_is_refused_by_name(sandbox):
    root, bin_dir, tmp = sandbox
    py = fake_python(tmp / 'py312', '3.12')
    out = find_python(root, bin_dir, tmp, SAPI_PYTHON=str(py))
    assert out.returncode != 0
    assert f'SAPI_PYTHON={py}' in out.stderr and "'3.12'" in out.stderr


def test_python3_11_on_path_is_used_without_uv(sandbox):
    root, bin_dir, tmp = sandbox
    py = fake_python(bin_dir / 'python3.11', '3.11')
    fake_uv(bin_dir / 'uv', None)
    out = find_python(root, bin_dir, tmp)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(py)
    assert not (tmp / 'log.uv').exists()


def test_a_python3_11_that_reports_another_version_is_not_trusted(sandbox):
    root, bin_dir, tmp = sandbox
    fake_python(bin_dir / 'python3.11', '3.12')
    (tmp / 'os-release').write_text('ID=debian\nVERSION_ID="13"\n')
    out = find_python(root, bin_dir, tmp)
    assert out.returncode != 0
    assert 'no CPython 3.11 found' in out.stderr


def test_uv_on_path_finds_a_managed_3_11(sandbox):
    root, bin_dir, tmp = sandbox
    managed = fake_python(tmp / 'uv-python3.11', '3.11')
    fake_uv(bin_dir / 'uv', managed)
    out = find_python(root, bin_dir, tmp)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(managed)
    assert 'found by uv' in out.stderr
    assert (tmp / 'log.uv').read_text().split('\n')[0] == 'python find 3.11'


def test_uv_installs_3_11_when_it_has_none(sandbox):
    root, bin_dir, tmp = sandbox
    template = fake_python(tmp / 'template', '3.11')
    fake_uv(bin_dir / 'uv', tmp / 'installed-python3.11', installs=template)
    out = find_python(root, bin_dir, tmp)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(tmp / 'installed-python3.11')
    assert "uv python install 3.11" in out.stderr
    assert 'python install 3.11' in (tmp / 'log.uv').read_text()


def test_without_uv_pip_installs_it_into_tools_then_uv_installs_python(sandbox):
    """Ubuntu 24.04's situation: python3 is 3.12 with pip, nothing else."""
    root, bin_dir, tmp = sandbox
    template = fake_python(tmp / 'template', '3.11')
    uv_template = fake_uv(tmp / 'uv-template', tmp / 'installed-python3.11', installs=template)
    fake_python(bin_dir / 'python3', '3.12', pip=True)
    out = find_python(root, bin_dir, tmp, FAKE_UV_TEMPLATE=str(uv_template))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(tmp / 'installed-python3.11')
    assert "installing uv" in out.stderr
    assert (tmp / 'log.pip').read_text().strip() == str(root / '.tools' / 'uv')
    assert (root / '.tools' / 'uv' / 'bin' / 'uv').exists()


@pytest.mark.parametrize('os_release,expected', [
    ('ID=ubuntu\nVERSION_ID="24.04"\n', 'ppa:deadsnakes/ppa'),
    ('ID=debian\nVERSION_ID="13"\n', 'pyenv install 3.11'),
    ('ID=debian\nVERSION_ID="12"\n', 'apt-get install python3.11 python3.11-venv'),
    ('ID=fedora\nVERSION_ID="41"\n', "uv python install 3.11"),
])
def test_where_nothing_works_it_fails_with_the_platform_s_commands(sandbox, os_release,
                                                                   expected):
    root, bin_dir, tmp = sandbox
    fake_uv(bin_dir / 'uv', None)  # uv present, but its download source is unreachable
    (tmp / 'os-release').write_text(os_release)
    out = find_python(root, bin_dir, tmp)
    assert out.returncode != 0
    assert out.stdout == ''
    assert 'could not provide CPython 3.11' in out.stderr
    assert expected in out.stderr
    assert 'SAPI_PYTHON=/path/to/python3.11 ./run.sh' in out.stderr
