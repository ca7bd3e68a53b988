name: panda
