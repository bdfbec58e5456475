from experiments.real_meshes.cli import main

main()
