<?xml version="1.0"?>
<package format="2">
  <name>shelfpick</name>
  <version>0.1.0</version>
  <description>Robot and scene models for shelfpick: humanoid, Kiva-pod shelf with checkerboard, APC 2016 item stand-ins.</description>
  <maintainer email="shelfpick@example.com">shelfpick</maintainer>
  <license>BSD-3-Clause</license>
</package>
