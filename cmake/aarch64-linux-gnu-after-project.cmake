# Run after project() in a cross build (see aarch64-linux-gnu.cmake).
foreach(lang C CXX)
  list(APPEND CMAKE_${lang}_IMPLICIT_INCLUDE_DIRECTORIES ${CMAKE_SYSROOT}/usr/include
       ${CMAKE_SYSROOT}/usr/include/aarch64-linux-gnu)
endforeach()
