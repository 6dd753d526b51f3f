project('gyrocli', 'c', 'cython',
  version: '0.1.0',
  default_options: ['buildtype=release', 'c_std=c11'])

py = import('python').find_installation(pure: false)
py.extension_module('_core',
  'gyrocli/_core.pyx',
  c_args: ['-O3'],
  cython_args: ['-3'],
  install: true,
  subdir: 'gyrocli')

py.install_sources(
  'gyrocli/__init__.py',
  'gyrocli/_layout.py',
  'gyrocli/_core.pyi',
  'gyrocli/angle.py',
  'gyrocli/cli.py',
  'gyrocli/config.py',
  'gyrocli/metrics.py',
  'gyrocli/signals.py',
  'gyrocli/simulate.py',
  'gyrocli/store.py',
  subdir: 'gyrocli')
