"""Install ``sscp_plugin``: lidar semantic scene completion with input
priors.

A wheel carries the repository's ``configs/`` and ``tools/`` as
``sscp_plugin/.mim/`` (:class:`BuildPyWithMim`) and the console scripts
``sscp-train``, ``sscp-test`` and ``sscp-config-path``.
"""
import os.path as osp
import shutil
from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

HERE = osp.dirname(osp.abspath(__file__))
# Repository directories shipped inside the package, OpenMMLab "mim" style:
# sscp_plugin/.mim/configs (what sscp-train resolves config names against
# and what user configs inherit) and sscp_plugin/.mim/tools.
MIM_DIRS = ('configs', 'tools')


def read_version() -> str:
    scope: dict = {}
    path = osp.join(HERE, 'sscp_plugin', 'version.py')
    with open(path, encoding='utf-8') as f:
        exec(f.read(), scope)
    return scope['__version__']


def read_readme() -> str:
    path = osp.join(HERE, 'README.md')
    if not osp.exists(path):
        return ''
    with open(path, encoding='utf-8') as f:
        return f.read()


class BuildPyWithMim(build_py):
    """``build_py`` that also copies :data:`MIM_DIRS` into the built
    package as ``sscp_plugin/.mim/<dir>``.

    The copy goes to the build directory only, never into the source tree,
    so a checkout stays clean. The whole directory is copied (no file list):
    configs inherit ``_base_`` files by relative path, so the tree keeps its
    structure. An editable install skips the copy: the package then finds
    the checkout's own ``configs/`` (:func:`sscp_plugin.cli.configs.
    config_root`).
    """

    def run(self):
        super().run()
        if getattr(self, 'editable_mode', False):
            return
        mim = osp.join(self.build_lib, 'sscp_plugin', '.mim')
        for name in MIM_DIRS:
            src = osp.join(HERE, name)
            if not osp.isdir(src):
                continue
            dst = osp.join(mim, name)
            # a fresh copy: a file deleted from the tree must not survive
            # in a reused build/ directory
            if osp.isdir(dst):
                shutil.rmtree(dst)
            shutil.copytree(
                src,
                dst,
                ignore=shutil.ignore_patterns('__pycache__', '*.py[cod]',
                                              '.*'))


INSTALL_REQUIRES = [
    # torch==2.13.0 (the on-disk CPU wheel) must satisfy this range.
    'torch>=2.1,<=2.14.1',
    'mmengine>=0.10.5,<0.11',
    'mmcv-lite>=2.1,<2.3',
    'numpy>=1.24,<2.6',  # numba needs numpy < 2.6
    'numba>=0.59',
    'spconv>=2.3.6',
    'matplotlib>=3.6',
    'pyyaml',
    'scipy>=1.10',  # k-d tree neighbours of the WaffleIron preprocessing
    'plotly>=5.20',  # the offline JS bundle of sscp-infer's HTML viewer
]

EXTRAS = {
    'vis': [
        'open3d-cpu>=0.18; platform_system == "Linux" '
        'and platform_machine == "x86_64"'
    ],
    'tests': ['pytest>=7', 'pytest-xdist', 'hypothesis', 'selenium>=4.15'],
    # linters pinned like .pre-commit-config.yaml
    'dev': [
        'flake8==7.3.0',
        'isort==6.0.1',
        'yapf==0.43.0',
        'pre-commit',
        'cosmic-ray>=8.3'  # tools/dev/mutation.sh
    ],
}
EXTRAS['tests'] += EXTRAS['vis']
EXTRAS['all'] = sorted(set(sum(EXTRAS.values(), [])))

ENTRY_POINTS = {
    'console_scripts': [
        'sscp-train = sscp_plugin.cli.train:console_main',
        'sscp-test = sscp_plugin.cli.test:console_main',
        'sscp-check-submission = '
        'sscp_plugin.cli.check_submission:console_main',
        'sscp-infer = sscp_plugin.cli.infer:console_main',
        'sscp-config-path = sscp_plugin.cli.configs:main',
    ],
}

setup(
    name='sscp_plugin',
    version=read_version(),
    description=('SSC-Priors for OpenMMLab: semantic and visibility input '
                 'priors for lidar semantic scene completion (mmengine '
                 'plugin)'),
    long_description=read_readme(),
    long_description_content_type='text/markdown',
    license='Apache-2.0',  # SPDX; no license classifier (deprecated)
    python_requires='>=3.9',
    packages=find_packages(include=['sscp_plugin', 'sscp_plugin.*', 'sscp']),
    include_package_data=True,
    install_requires=INSTALL_REQUIRES,
    extras_require=EXTRAS,
    entry_points=ENTRY_POINTS,
    cmdclass={'build_py': BuildPyWithMim},
    zip_safe=False,  # configs are read from the package directory
    classifiers=[
        'Programming Language :: Python :: 3',
        'Topic :: Scientific/Engineering :: Artificial Intelligence',
    ],
)
