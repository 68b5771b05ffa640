"""Install ``sscp_plugin`` — lidar semantic scene completion with input priors."""
import os.path as osp

from setuptools import find_packages, setup

HERE = osp.dirname(osp.abspath(__file__))


def read_version() -> str:
    scope: dict = {}
    with open(osp.join(HERE, 'sscp_plugin', 'version.py'), encoding='utf-8') as f:
        exec(f.read(), scope)
    return scope['__version__']


def read_readme() -> str:
    path = osp.join(HERE, 'README.md')
    if not osp.exists(path):
        return ''
    with open(path, encoding='utf-8') as f:
        return f.read()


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
]

EXTRAS = {
    'vis': ['open3d-cpu>=0.18; platform_system == "Linux" and platform_machine == "x86_64"'],
    'tests': ['pytest>=7', 'pytest-xdist'],
}
EXTRAS['tests'] += EXTRAS['vis']
EXTRAS['all'] = sorted(set(sum(EXTRAS.values(), [])))

setup(
    name='sscp_plugin',
    version=read_version(),
    description=('SSC-Priors for OpenMMLab: semantic and visibility input priors '
                 'for lidar semantic scene completion (mmengine plugin)'),
    long_description=read_readme(),
    long_description_content_type='text/markdown',
    license='Apache-2.0',
    python_requires='>=3.9',
    packages=find_packages(include=['sscp_plugin', 'sscp_plugin.*', 'sscp']),
    include_package_data=True,
    install_requires=INSTALL_REQUIRES,
    extras_require=EXTRAS,
    classifiers=[
        'Programming Language :: Python :: 3',
        'License :: OSI Approved :: Apache Software License',
        'Topic :: Scientific/Engineering :: Artificial Intelligence',
    ],
)
