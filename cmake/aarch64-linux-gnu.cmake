# Cross-compiling for the Jetson (aarch64, Debian/Ubuntu multiarch layout) with Debian's
# crossbuild-essential-arm64 against a sysroot of arm64 -dev packages (scripts/cross_arm64.sh).
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
# try_compile projects read this file again without the cache: the environment carries the sysroot.
if(NOT ORTHONAV_SYSROOT AND DEFINED ENV{ORTHONAV_SYSROOT})
  set(ORTHONAV_SYSROOT $ENV{ORTHONAV_SYSROOT})
endif()
if(NOT ORTHONAV_SYSROOT)
  message(FATAL_ERROR "give -DORTHONAV_SYSROOT=DIR (scripts/cross_arm64.sh makes one)")
endif()
set(ENV{ORTHONAV_SYSROOT} ${ORTHONAV_SYSROOT})
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES ORTHONAV_SYSROOT)
set(CMAKE_SYSROOT ${ORTHONAV_SYSROOT})
set(CMAKE_FIND_ROOT_PATH ${ORTHONAV_SYSROOT})
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)  # python3, the host's tools
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)
# pkg-config reads the sysroot's .pc files and prefixes their paths with it.
set(ENV{PKG_CONFIG_SYSROOT_DIR} ${ORTHONAV_SYSROOT})
set(ENV{PKG_CONFIG_LIBDIR} ${ORTHONAV_SYSROOT}/usr/lib/aarch64-linux-gnu/pkgconfig:${ORTHONAV_SYSROOT}/usr/share/pkgconfig)
set(ENV{PKG_CONFIG_PATH} "")
# The linker resolves the libraries' own dependencies inside the sysroot.
set(CMAKE_EXE_LINKER_FLAGS_INIT "-Wl,-rpath-link,${ORTHONAV_SYSROOT}/usr/lib/aarch64-linux-gnu -Wl,-rpath-link,${ORTHONAV_SYSROOT}/lib/aarch64-linux-gnu")
set(CMAKE_SHARED_LINKER_FLAGS_INIT "${CMAKE_EXE_LINKER_FLAGS_INIT}")
# Test binaries (and gtest's discovery) run under qemu-user with the sysroot's loader and libraries.
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64-static -L ${ORTHONAV_SYSROOT})
# Imported targets name the sysroot's /usr/include as an include directory; it is the compiler's
# own (implicit) one, and passed again as -isystem it would shadow libstdc++'s headers. After
# project(), mark it implicit so CMake leaves it out.
set(CMAKE_PROJECT_INCLUDE ${CMAKE_CURRENT_LIST_DIR}/aarch64-linux-gnu-after-project.cmake)
