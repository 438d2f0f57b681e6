# Installation and the Debian package. `cmake --install` puts the three
# programs, their man pages, the systemd units (not enabled), the bash
# completion and deploy/ (as documentation) under CMAKE_INSTALL_PREFIX;
# `cpack -G DEB` makes the same tree into metrofarm_VERSION_ARCH.deb with
# prefix /usr and its library dependencies found by dpkg-shlibdeps.
include(GNUInstallDirs)

install(TARGETS metrofarm metrofarm-coordinator metrofarm-worker
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# Debian installs man pages compressed (gzip -n: no name or time inside,
# so the package is reproducible).
set(MF_MAN_PAGES metrofarm.1 metrofarm-coordinator.8 metrofarm-worker.8)
set(MF_MAN_GZ)
foreach(page ${MF_MAN_PAGES})
  set(gz ${CMAKE_BINARY_DIR}/man/${page}.gz)
  add_custom_command(OUTPUT ${gz}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_BINARY_DIR}/man
    COMMAND gzip -9n -c ${CMAKE_SOURCE_DIR}/docs/man/${page} > ${gz}
    DEPENDS ${CMAKE_SOURCE_DIR}/docs/man/${page} VERBATIM)
  list(APPEND MF_MAN_GZ ${gz})
  string(REGEX MATCH "[0-9]$" section ${page})
  install(FILES ${gz} DESTINATION ${CMAKE_INSTALL_MANDIR}/man${section})
endforeach()
add_custom_target(mf_man_pages ALL DEPENDS ${MF_MAN_GZ})

install(FILES ${CMAKE_SOURCE_DIR}/deploy/bash-completion/metrofarm
  DESTINATION ${CMAKE_INSTALL_DATADIR}/bash-completion/completions)

# The units in deploy/systemd/ name /usr/local/bin (a build installed by
# hand); the installed copies name the programs where this install puts
# them. The prefix is read at install time, as cpack sets its own.
install(CODE "
  foreach(unit metrofarm-coordinator.service metrofarm-worker@.service)
    file(READ \"${CMAKE_SOURCE_DIR}/deploy/systemd/\${unit}\" text)
    string(REPLACE \"/usr/local/bin/\" \"\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_BINDIR}/\"
      text \"\${text}\")
    file(WRITE \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/lib/systemd/system/\${unit}\" \"\${text}\")
    message(STATUS \"Installing: \$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/lib/systemd/system/\${unit}\")
  endforeach()")

install(DIRECTORY ${CMAKE_SOURCE_DIR}/deploy/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/deploy
  PATTERN "package.cmake" EXCLUDE PATTERN "debian" EXCLUDE PATTERN "examples" EXCLUDE)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/deploy/examples/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/examples)
install(FILES ${CMAKE_SOURCE_DIR}/README.md ${CMAKE_SOURCE_DIR}/docs/operations.md
  ${CMAKE_SOURCE_DIR}/docs/protocol.md ${CMAKE_SOURCE_DIR}/docs/security.md
  DESTINATION ${CMAKE_INSTALL_DOCDIR})

set(MF_PACKAGE_CONTACT "metrofarm maintainers <maintainers@metrofarm.invalid>"
  CACHE STRING "Maintainer field of the Debian package")
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME metrofarm)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT ${MF_PACKAGE_CONTACT})
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "render farm for Markov chain Monte Carlo light transport")
set(CPACK_PACKAGE_DESCRIPTION "metrofarm renders scenes with PSSMLT and multiplexed MLT, alone or\n\
on a farm: a coordinator daemon leases chain groups to worker daemons on\n\
any number of machines and merges their film deltas. This package holds\n\
the metrofarm command, metrofarm-coordinator and metrofarm-worker, their\n\
systemd units (installed disabled) and the deploy files.")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_STRIP_FILES ON)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION graphics)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
  ${CMAKE_SOURCE_DIR}/deploy/debian/postinst ${CMAKE_SOURCE_DIR}/deploy/debian/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
set(CPACK_OUTPUT_FILE_PREFIX ${CMAKE_BINARY_DIR}/package)
include(CPack)
