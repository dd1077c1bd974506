<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>
<qgis hasScaleBasedVisibilityFlag="0" version="3.22.16-Białowieża" maxScale="0" minScale="1e+08" styleCategories="AllStyleCategories">
  <flags>
    <Identifiable>1</Identifiable>
    <Removable>1</Removable>
    <Searchable>1</Searchable>
    <Private>0</Private>
  </flags>
  <temporal fetchMode="0" mode="0" enabled="0">
    <fixedRange>
      <start></start>
      <end></end>
    </fixedRange>
  </temporal>
  <customproperties>
    <Option type="Map">
      <Option type="QString" name="identify/format" value="Value"/>
    </Option>
  </customproperties>
  <pipe-data-defined-properties>
    <Option type="Map">
      <Option type="QString" name="name" value=""/>
      <Option name="properties"/>
      <Option type="QString" name="type" value="collection"/>
    </Option>
  </pipe-data-defined-properties>
  <pipe>
    <provider>
      <resampling zoomedInResamplingMethod="nearestNeighbour" maxOversampling="2" enabled="false" zoomedOutResamplingMethod="nearestNeighbour"/>
    </provider>
    <rasterrenderer type="singlebandpseudocolor" alphaBand="-1" nodataColor="" band="1" classificationMax="20" classificationMin="0" opacity="1">
      <minMaxOrigin>
        <limits>None</limits>
        <extent>WholeRaster</extent>
        <statAccuracy>Estimated</statAccuracy>
        <cumulativeCutLower>0.02</cumulativeCutLower>
        <cumulativeCutUpper>0.98</cumulativeCutUpper>
        <stdDevFactor>2</stdDevFactor>
      </minMaxOrigin>
      <rastershader>
        <colorrampshader minimumValue="0" labelPrecision="2" clip="0" colorRampType="INTERPOLATED" maximumValue="20" classificationMode="1">
          <colorramp type="gradient" name="[source]">
            <Option type="Map">
              <Option type="QString" name="color1" value="68,1,84,255"/>
              <Option type="QString" name="color2" value="253,231,37,255"/>
              <Option type="QString" name="discrete" value="0"/>
              <Option type="QString" name="rampType" value="gradient"/>
              <Option type="QString" name="stops" value="0.0196078;70,8,92,255:0.0392157;71,16,99,255:0.0588235;72,23,105,255:0.0784314;72,29,111,255:0.0980392;72,36,117,255:0.117647;71,42,122,255:0.137255;70,48,126,255:0.156863;69,55,129,255:0.176471;67,61,132,255:0.196078;65,66,135,255:0.215686;63,72,137,255:0.235294;61,78,138,255:0.254902;58,83,139,255:0.27451;56,89,140,255:0.294118;53,94,141,255:0.313725;51,99,141,255:0.333333;49,104,142,255:0.352941;46,109,142,255:0.372549;44,113,142,255:0.392157;42,118,142,255:0.411765;41,123,142,255:0.431373;39,128,142,255:0.45098;37,132,142,255:0.470588;35,137,142,255:0.490196;33,142,141,255:0.509804;32,146,140,255:0.529412;31,151,139,255:0.54902;30,156,137,255:0.568627;31,161,136,255:0.588235;33,165,133,255:0.607843;36,170,131,255:0.627451;40,174,128,255:0.647059;46,179,124,255:0.666667;53,183,121,255:0.686275;61,188,116,255:0.705882;70,192,111,255:0.72549;80,196,106,255:0.745098;90,200,100,255:0.764706;101,203,94,255:0.784314;112,207,87,255:0.803922;124,210,80,255:0.823529;137,213,72,255:0.843137;149,216,64,255:0.862745;162,218,55,255:0.882353;176,221,47,255:0.901961;189,223,38,255:0.921569;202,225,31,255:0.941176;216,226,25,255:0.960784;229,228,25,255:0.980392;241,229,29,255"/>
            </Option>
            <prop v="68,1,84,255" k="color1"/>
            <prop v="253,231,37,255" k="color2"/>
            <prop v="0" k="discrete"/>
            <prop v="gradient" k="rampType"/>
            <prop v="0.0196078;70,8,92,255:0.0392157;71,16,99,255:0.0588235;72,23,105,255:0.0784314;72,29,111,255:0.0980392;72,36,117,255:0.117647;71,42,122,255:0.137255;70,48,126,255:0.156863;69,55,129,255:0.176471;67,61,132,255:0.196078;65,66,135,255:0.215686;63,72,137,255:0.235294;61,78,138,255:0.254902;58,83,139,255:0.27451;56,89,140,255:0.294118;53,94,141,255:0.313725;51,99,141,255:0.333333;49,104,142,255:0.352941;46,109,142,255:0.372549;44,113,142,255:0.392157;42,118,142,255:0.411765;41,123,142,255:0.431373;39,128,142,255:0.45098;37,132,142,255:0.470588;35,137,142,255:0.490196;33,142,141,255:0.509804;32,146,140,255:0.529412;31,151,139,255:0.54902;30,156,137,255:0.568627;31,161,136,255:0.588235;33,165,133,255:0.607843;36,170,131,255:0.627451;40,174,128,255:0.647059;46,179,124,255:0.666667;53,183,121,255:0.686275;61,188,116,255:0.705882;70,192,111,255:0.72549;80,196,106,255:0.745098;90,200,100,255:0.764706;101,203,94,255:0.784314;112,207,87,255:0.803922;124,210,80,255:0.823529;137,213,72,255:0.843137;149,216,64,255:0.862745;162,218,55,255:0.882353;176,221,47,255:0.901961;189,223,38,255:0.921569;202,225,31,255:0.941176;216,226,25,255:0.960784;229,228,25,255:0.980392;241,229,29,255" k="stops"/>
          </colorramp>
          <item value="0" alpha="255" label="0" color="#440154"/>
          <item value="0.392156" alpha="255" label="0.392" color="#46085c"/>
          <item value="0.784314" alpha="255" label="0.784" color="#471063"/>
          <item value="1.17647" alpha="255" label="1.18" color="#481769"/>
          <item value="1.568628" alpha="255" label="1.57" color="#481d6f"/>
          <item value="1.960784" alpha="255" label="1.96" color="#482475"/>
          <item value="2.35294" alpha="255" label="2.35" color="#472a7a"/>
          <item value="2.7451" alpha="255" label="2.75" color="#46307e"/>
          <item value="3.13726" alpha="255" label="3.14" color="#453781"/>
          <item value="3.52942" alpha="255" label="3.53" color="#433d84"/>
          <item value="3.92156" alpha="255" label="3.92" color="#414287"/>
          <item value="4.31372" alpha="255" label="4.31" color="#3f4889"/>
          <item value="4.705880000000001" alpha="255" label="4.71" color="#3d4e8a"/>
          <item value="5.09804" alpha="255" label="5.1" color="#3a538b"/>
          <item value="5.4902" alpha="255" label="5.49" color="#38598c"/>
          <item value="5.88236" alpha="255" label="5.88" color="#355e8d"/>
          <item value="6.2745" alpha="255" label="6.27" color="#33638d"/>
          <item value="6.66666" alpha="255" label="6.67" color="#31688e"/>
          <item value="7.05882" alpha="255" label="7.06" color="#2e6d8e"/>
          <item value="7.45098" alpha="255" label="7.45" color="#2c718e"/>
          <item value="7.84314" alpha="255" label="7.84" color="#2a768e"/>
          <item value="8.2353" alpha="255" label="8.24" color="#297b8e"/>
          <item value="8.62746" alpha="255" label="8.63" color="#27808e"/>
          <item value="9.0196" alpha="255" label="9.02" color="#25848e"/>
          <item value="9.411760000000001" alpha="255" label="9.41" color="#23898e"/>
          <item value="9.80392" alpha="255" label="9.8" color="#218e8d"/>
          <item value="10.19608" alpha="255" label="10.2" color="#20928c"/>
          <item value="10.588239999999999" alpha="255" label="10.6" color="#1f978b"/>
          <item value="10.9804" alpha="255" label="11" color="#1e9c89"/>
          <item value="11.37254" alpha="255" label="11.4" color="#1fa188"/>
          <item value="11.7647" alpha="255" label="11.8" color="#21a585"/>
          <item value="12.15686" alpha="255" label="12.2" color="#24aa83"/>
          <item value="12.549019999999999" alpha="255" label="12.5" color="#28ae80"/>
          <item value="12.941180000000001" alpha="255" label="12.9" color="#2eb37c"/>
          <item value="13.33334" alpha="255" label="13.3" color="#35b779"/>
          <item value="13.7255" alpha="255" label="13.7" color="#3dbc74"/>
          <item value="14.11764" alpha="255" label="14.1" color="#46c06f"/>
          <item value="14.509799999999998" alpha="255" label="14.5" color="#50c46a"/>
          <item value="14.90196" alpha="255" label="14.9" color="#5ac864"/>
          <item value="15.29412" alpha="255" label="15.3" color="#65cb5e"/>
          <item value="15.68628" alpha="255" label="15.7" color="#70cf57"/>
          <item value="16.07844" alpha="255" label="16.1" color="#7cd250"/>
          <item value="16.470579999999998" alpha="255" label="16.5" color="#89d548"/>
          <item value="16.862740000000002" alpha="255" label="16.9" color="#95d840"/>
          <item value="17.2549" alpha="255" label="17.3" color="#a2da37"/>
          <item value="17.64706" alpha="255" label="17.6" color="#b0dd2f"/>
          <item value="18.03922" alpha="255" label="18" color="#bddf26"/>
          <item value="18.43138" alpha="255" label="18.4" color="#cae11f"/>
          <item value="18.823520000000002" alpha="255" label="18.8" color="#d8e219"/>
          <item value="19.21568" alpha="255" label="19.2" color="#e5e419"/>
          <item value="19.60784" alpha="255" label="19.6" color="#f1e51d"/>
          <item value="20" alpha="255" label="20" color="#fde725"/>
          <rampLegendSettings useContinuousLegend="1" suffix=" m" minimumLabel="" direction="0" maximumLabel="" orientation="2" prefix="">
            <numericFormat id="basic">
              <Option type="Map">
                <Option type="QChar" name="decimal_separator" value=""/>
                <Option type="int" name="decimals" value="2"/>
                <Option type="int" name="rounding_type" value="0"/>
                <Option type="bool" name="show_plus" value="false"/>
                <Option type="bool" name="show_thousand_separator" value="true"/>
                <Option type="bool" name="show_trailing_zeros" value="false"/>
                <Option type="QChar" name="thousand_separator" value=""/>
              </Option>
            </numericFormat>
          </rampLegendSettings>
        </colorrampshader>
      </rastershader>
    </rasterrenderer>
    <brightnesscontrast brightness="0" gamma="1" contrast="0"/>
    <huesaturation colorizeStrength="100" grayscaleMode="0" colorizeRed="255" saturation="0" colorizeOn="0" invertColors="0" colorizeGreen="128" colorizeBlue="128"/>
    <rasterresampler maxOversampling="2"/>
    <resamplingStage>resamplingFilter</resamplingStage>
  </pipe>
  <blendMode>0</blendMode>
</qgis>
