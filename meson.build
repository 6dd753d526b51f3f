project('gyrocli', 'c', 'cython',
  version: '0.1.0',
  default_options: ['buildtype=release', 'c_std=c11'])

py = import('python').find_installation(pure: false)

# The kernel contract is written once, in contract.h; Cython reads it through declarations
# generated from it (contract.py), so no field or offset is written twice.
contract_pxi = custom_target('contract.pxi',
  input: 'gyrocli/kernel/contract.h',
  output: 'contract.pxi',
  depend_files: files('gyrocli/kernel/contract.py'),
  command: [py, files('gyrocli/kernel/contract.py'), '@INPUT@', '@OUTPUT@'])

# Bit-identical runs, alone or in a batch, on any x86-64: no FMA contraction, no reassociation
# (never -ffast-math), transcendental functions from libm one value at a time. Without trapping
# math the compiler may compute both sides of a choice and select, which changes no result
# (docs/kernel.md, "Batches"). tests/test_kernel_isa.py builds the step with these flags for
# baseline x86-64 and for AVX2 and compares the bits.
# The vector types of lanes.h pass through always-inlined helpers only, so GCC's note that
# their calling convention differs between instruction sets (-Wpsabi) concerns no call.
kernel_c_args = ['-O3', '-ffp-contract=off', '-fno-trapping-math', '-Wno-psabi']

py.extension_module('_core',
  'gyrocli/kernel/_core.pyx', contract_pxi,
  c_args: kernel_c_args,
  include_directories: include_directories('gyrocli/kernel'),
  cython_args: ['-3', '-I', meson.current_build_dir()],
  install: true,
  subdir: 'gyrocli/kernel')

# The direct-angle control methods beside the paper's (controller.kind), an entry point of
# their own: the true plant and the integration settings are the contract's (methods.h includes
# contract.h); their own settings, state and trace row are written once in methods.h, in the
# contract's format, and read by Cython through the declarations contract.py generates from it.
methods_pxi = custom_target('methods.pxi',
  input: 'gyrocli/kernel/methods.h',
  output: 'methods.pxi',
  depend_files: files('gyrocli/kernel/contract.py'),
  command: [py, files('gyrocli/kernel/contract.py'), '@INPUT@', '@OUTPUT@'])

py.extension_module('_methods',
  'gyrocli/kernel/_methods.pyx', contract_pxi, methods_pxi,
  c_args: ['-O3'],
  include_directories: include_directories('gyrocli/kernel'),
  cython_args: ['-3', '-I', meson.current_build_dir()],
  install: true,
  subdir: 'gyrocli/kernel')

# The angle readout's second-order sections (scipy.signal.sosfilt's arithmetic, bit for bit),
# so that a run needs no scipy.signal; no FMA contraction, as for the kernel.
py.extension_module('_readout',
  'gyrocli/analysis/_readout.pyx',
  c_args: ['-O3', '-ffp-contract=off'],
  cython_args: ['-3'],
  install: true,
  subdir: 'gyrocli/analysis')

# Every Python module of the package (contract.h, methods.h and contract.py with it); the
# compiled kernels are installed above.
install_subdir('gyrocli', install_dir: py.get_install_dir(),
  exclude_files: ['kernel/_core.pyx', 'kernel/_methods.pyx', 'analysis/_readout.pyx'])
