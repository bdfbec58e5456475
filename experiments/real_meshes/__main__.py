from experiments.malloc import reexec_with_hugetlb

reexec_with_hugetlb()

from experiments.real_meshes.cli import main  # noqa: E402

main()
