<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget parent="main_window" name="Main Window">
  <Tab tab_name="tracking and timing" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.500000;0.500000" count="2">
     <DockArea name="e1 per joint [rad]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/e1[0]" color="#1f77b4"/>
       <curve name="/stoftsmc/cycle/e1[1]" color="#ff7f0e"/>
       <curve name="/stoftsmc/cycle/e1[2]" color="#2ca02c"/>
       <curve name="/stoftsmc/cycle/e1[3]" color="#d62728"/>
       <curve name="/stoftsmc/cycle/e1[4]" color="#9467bd"/>
       <curve name="/stoftsmc/cycle/e1[5]" color="#8c564b"/>
      </plot>
     </DockArea>
     <DockArea name="timing [ns]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/latency_ns" color="#1f77b4"/>
       <curve name="/stoftsmc/cycle/compute_ns" color="#ff7f0e"/>
       <curve name="/stoftsmc/cycle/wake_late_ns" color="#d62728"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="tau against its limit" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.166667;0.166667;0.166667;0.166667;0.166667;0.166667" count="6">
     <DockArea name="joint 0: tau and tau_cmd [N*m]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/tau[0]" color="#1f77b4"/>
       <curve name="/stoftsmc/cycle/tau_cmd[0]" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="joint 1: tau and tau_cmd [N*m]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/tau[1]" color="#1f77b4"/>
       <curve name="/stoftsmc/cycle/tau_cmd[1]" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="joint 2: tau and tau_cmd [N*m]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/tau[2]" color="#1f77b4"/>
       <curve name="/stoftsmc/cycle/tau_cmd[2]" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="joint 3: tau and tau_cmd [N*m]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/tau[3]" color="#1f77b4"/>
       <curve name="/stoftsmc/cycle/tau_cmd[3]" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="joint 4: tau and tau_cmd [N*m]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/tau[4]" color="#1f77b4"/>
       <curve name="/stoftsmc/cycle/tau_cmd[4]" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="joint 5: tau and tau_cmd [N*m]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/tau[5]" color="#1f77b4"/>
       <curve name="/stoftsmc/cycle/tau_cmd[5]" color="#d62728"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="z3 against d_true" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.166667;0.166667;0.166667;0.166667;0.166667;0.166667" count="6">
     <DockArea name="joint 0: z3 and d_true [rad/s^2]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/z3[0]" color="#2ca02c"/>
       <curve name="/stoftsmc/cycle/d_true[0]" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="joint 1: z3 and d_true [rad/s^2]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/z3[1]" color="#2ca02c"/>
       <curve name="/stoftsmc/cycle/d_true[1]" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="joint 2: z3 and d_true [rad/s^2]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/z3[2]" color="#2ca02c"/>
       <curve name="/stoftsmc/cycle/d_true[2]" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="joint 3: z3 and d_true [rad/s^2]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/z3[3]" color="#2ca02c"/>
       <curve name="/stoftsmc/cycle/d_true[3]" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="joint 4: z3 and d_true [rad/s^2]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/z3[4]" color="#2ca02c"/>
       <curve name="/stoftsmc/cycle/d_true[4]" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="joint 5: z3 and d_true [rad/s^2]">
      <plot flip_x="false" flip_y="false" style="Lines" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/stoftsmc/cycle/z3[5]" color="#2ca02c"/>
       <curve name="/stoftsmc/cycle/d_true[5]" color="#7f7f7f"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="events" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="1" count="1">
     <DockArea name="events: /rosout level (20 info, 30 warning, 50 fault)">
      <plot flip_x="false" flip_y="false" style="Dots" mode="TimeSeries">
       <range bottom="0" right="1" top="1" left="0"/>
       <limitY/>
       <curve name="/rosout/level" color="#d62728"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
  <plugin ID="DataLoad ROS2 bags"/>
  <plugin ID="ROS2 Topic Re-Publisher"/>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
