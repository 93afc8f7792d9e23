version: 1
name: béd
