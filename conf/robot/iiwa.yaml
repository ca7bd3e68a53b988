name: iiwa
