Model:
  Dimension: 3
  Discretization_Type:
    Spatial: finite_difference
    Time: central_difference
  Final_Time: 6.000000e-02
  Time_Steps: 200000
Policy:
  Enable_PostProcessing: true
Container:
  Geometry:
    Type: cuboid
    Parameters: [0.000000e+00, 0.000000e+00, 0.000000e+00, 2.000000e-03, 5.000000e-03, 0.000000e+00]
Zone:
  Zones: 2
  Zone_1:
    Is_Wall: false
  Zone_2:
    Is_Wall: false
Particle:
  Test_Name: two_particle_3D
  Zone_1:
    Type: sphere
    Parameters: [1.000000e-03, 0.000000e+00, 0.000000e+00, 0.000000e+00]
  Zone_2:
    Type: sphere
    Parameters: [1.000000e-03, 0.000000e+00, 0.000000e+00, 0.000000e+00]
Particle_Generation:
  From_File: particle_locations_0.csv
  File_Data_Type: loc_rad_orient
Mesh:
  Zone_1:
    File: mesh_sphere_1_0.msh 
  Zone_2:
    File: mesh_sphere_2_0.msh 
Contact:
  Zone_11:
    Contact_Radius_Factor: 9.500000e-01
    Damping_On: false
    Friction_On: false
    Kn: 1.591549e+24
    Epsilon: 9.000000e-01
    Friction_Coeff: 5.000000e-01
    Kn_Factor: 1.0
    Beta_n_Factor: 1.000000e+02
  Zone_12:
    Contact_Radius_Factor: 9.500000e-01
    Damping_On: false
    Friction_On: false
    Kn: 1.591549e+24
    Epsilon: 9.000000e-01
    Friction_Coeff: 5.000000e-01
    Kn_Factor: 1.0
    Beta_n_Factor: 1.000000e+02
  Zone_22:
    Contact_Radius_Factor: 9.500000e-01
    Damping_On: false
    Friction_On: false
    Kn: 1.591549e+24
    Epsilon: 9.000000e-01
    Friction_Coeff: 5.000000e-01
    Kn_Factor: 1.0
    Beta_n_Factor: 1.000000e+02
Neighbor:
  Update_Criteria: simple_all
  Search_Factor: 1e+01
  Search_Interval: 40
Material:
  Zone_1:
    Type: PDState
    Horizon: 6.000000e-04
    Density: 1.200000e+03
    Compute_From_Classical: true
    K: 2.160000e+07
    G: 1.296000e+07
    Gc: 5.000000e+01
    Influence_Function:
      Type: 1
  Zone_2:
    Type: PDState
    Horizon: 6.000000e-04
    Density: 1.200000e+03
    Compute_From_Classical: true
    K: 2.160000e+07
    G: 1.296000e+07
    Gc: 5.000000e+01
    Influence_Function:
      Type: 1
Force_BC:
  Gravity: [0.000000e+00, -1.000000e+01, 0.000000e+00]
IC:
  Constant_Velocity:
    Velocity_Vector: [0.000000e+00, -8.944272e-02, 0.000000e+00]
    Particle_List: [1]
Displacement_BC:
  Sets: 1
  Set_1:
    Particle_List: [0]
    Direction: [1,2,3]
    Time_Function:
      Type: constant
      Parameters:
        - 0.0
    Spatial_Function:
      Type: constant
    Zero_Displacement: true
Output:
  Path: ../out/
  Tags:
    - Displacement
    - Velocity
    - Force
    - Force_Density
    - Damage_Z
    - Damage
    - Nodal_Volume
    - Zone_ID
    - Particle_ID
    - Fixity
    - Force_Fixity
    - Contact_Nodes
    - No_Fail_Node
    - Boundary_Node_Flag
    - Theta
  Output_Interval: 5000
  Compress_Type: zlib
  Perform_FE_Out: false
  Perform_Out: true
  Test_Output_Interval: 5000
  Debug: 3
  Tag_PP: 0
